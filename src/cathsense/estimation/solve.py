"""Least-squares solves of the observation equation under contact hypotheses (PHYSICS.md §4b).

Both solves work in ΔM space, whitened by the per-unit noise of ΔM, so that
units with larger hole radii (noisier moments) weigh less. The point-force solves take
either one std per unit or each unit's 2 × 2 whitening C_k^(−1/2)
(:mod:`cathsense.estimation.dm_noise`): a noise that is larger along one direction (a
cable stuck in its holes) weighs ΔM less along that direction only.

- Pure moment at unit c's end disk, ⊥ z_(c−1): two unknowns, the two equations
  of S_c. Exactly eq. 19 (N̂ = −ΔM_c) for a planar, in-plane moment.
- Frictionless point force normal to the backbone at fraction σ of unit c:
  unknowns (f_x, f_y, σ) in the cross-section frame at σ, against the 2c
  equations of units 1…c: observable for c ≥ 2 only. A tangential (friction)
  component cannot be separated from a normal one and is not modelled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cathsense._kernels.mean import point_pose
from cathsense.estimation.observation import LoadSensitivity
from cathsense.util.types import FloatArray

SensFn = Callable[[int, float], LoadSensitivity]


@dataclass(frozen=True)
class MomentSolution:
    """torque_local: (2,) in frame {c−1}; torque_base: (3,) in frame {0}."""

    torque_local: FloatArray
    torque_base: FloatArray


def solve_pure_moment(
    sens: SensFn, frames: FloatArray, dM: FloatArray, unit: int
) -> MomentSolution:
    """The article's contact torque: N ⊥ z_(c−1) at unit c's end disk that explains S_c.

    sens(unit, sigma) gives the observation model's sensitivity; frames (N + 1, 4, 4);
    dM (N, 2) measured change of driving moments.
    """
    s = sens(unit, 1.0)
    R = frames[unit, :3, :3]
    # S_c = Σ_{k≥c} ΔM_k; the load on unit c only acts through units ≤ c, so S_c = ΔM_c
    A = s.dM_dN[unit] @ R[:, :2]  # (2, 2): ΔM_c per unit (n_x, n_y) in frame {c−1}
    n = np.linalg.solve(A, dM[unit])
    return MomentSolution(n, R[:, :2] @ n)


@dataclass(frozen=True)
class PointSolution:
    """Force (3,) and torque about o_(c−1) (3,) in frame {0}; contact point as a fraction."""

    force_base: FloatArray
    sigma: float
    sigma_std: float
    torque_origin_base: FloatArray
    cost: float
    iterations: int


def _whitening(dM_std: FloatArray, whiten: FloatArray | None) -> FloatArray:
    """Each unit's whitening (N, 2, 2): ``whiten``, or 1/dM_std (N,) times the identity."""
    if whiten is not None:
        return np.asarray(whiten, dtype=float)
    return np.asarray((1.0 / np.asarray(dM_std, float))[:, None, None] * np.eye(2))


def _normal_basis(
    frames: FloatArray, uv: FloatArray, L: FloatArray, c: int, sigma: float
) -> tuple[FloatArray, FloatArray]:
    pose = np.empty((4, 4))
    point_pose(frames, uv, L, c, sigma, pose)
    return pose[:3, :2].copy(), pose[:3, 3].copy()


def solve_point_force(
    sens: SensFn,
    frames: FloatArray,
    uv: FloatArray,
    lengths: FloatArray,
    dM: FloatArray,
    unit: int,
    dM_std: FloatArray,
    *,
    grid: int = 11,
    max_iter: int = 30,
    tol: float = 1e-13,
    whiten: FloatArray | None = None,
) -> PointSolution:
    """Force normal to the backbone and its point on unit c ≥ 2 (0-based ``unit`` ≥ 1).

    Variable projection: for each σ the force is linear least squares; σ is
    found on a grid, then refined by Gauss–Newton on (f, σ) with a central
    difference in σ. dM: (N, 2); dM_std: (N,) noise std of each unit's ΔM; whiten
    (N, 2, 2): each unit's whitening, used instead of dM_std where given.
    """
    if unit < 1:
        raise ValueError("a point force on unit 1 is not observable from the cables")
    rows = slice(0, unit + 1)
    W = _whitening(dM_std, whiten)[rows]
    y = np.einsum("kab,kb->ka", W, dM[rows]).reshape(-1)

    def design(sigma: float) -> FloatArray:
        s = sens(unit, sigma)
        E, _ = _normal_basis(frames, uv, lengths, unit, sigma)
        return np.einsum("kab,kbc->kac", W, s.dM_dF[rows] @ E).reshape(-1, 2)

    cost, sigma = np.inf, 0.5
    f: FloatArray = np.zeros(2)
    for s_try in np.linspace(0.0, 1.0, grid)[1:]:
        A = design(float(s_try))
        f_try = np.asarray(np.linalg.lstsq(A, y, rcond=None)[0], dtype=float)
        c_try = float(np.sum((A @ f_try - y) ** 2))
        if c_try < cost:
            cost, sigma, f = c_try, float(s_try), f_try
    h = 1e-6
    it = 0
    J = np.zeros((y.size, 3))
    for it in range(1, max_iter + 1):  # noqa: B007 - `it` is reported
        A = design(sigma)
        r = A @ f - y
        sp, sm = min(sigma + h, 1.0), max(sigma - h, 0.0)
        J[:, :2] = A
        J[:, 2] = ((design(sp) - design(sm)) @ f) / (sp - sm)
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        new_sigma = float(np.clip(sigma + step[2], 1e-6, 1.0))
        f = f + step[:2]
        moved = abs(new_sigma - sigma)
        sigma = new_sigma
        if moved < 1e-12 and np.linalg.norm(step[:2]) <= 1e-12 * max(float(np.linalg.norm(f)), tol):
            break
    A = design(sigma)
    r = A @ f - y
    cost = float(r @ r)
    sp, sm = min(sigma + h, 1.0), max(sigma - h, 0.0)
    J[:, :2] = A
    J[:, 2] = ((design(sp) - design(sm)) @ f) / (sp - sm)
    try:
        cov = np.linalg.inv(J.T @ J)
        sigma_std = float(np.sqrt(max(cov[2, 2], 0.0)))
    except np.linalg.LinAlgError:
        sigma_std = float("inf")
    E, p_c = _normal_basis(frames, uv, lengths, unit, sigma)
    force = E @ f
    torque = np.cross(p_c - frames[unit, :3, 3], force)
    return PointSolution(force, sigma, sigma_std, torque, cost, it)


__all__ = [
    "MomentSolution",
    "PointSolution",
    "solve_force_at_point",
    "solve_point_force",
    "solve_pure_moment",
]


def solve_force_at_point(
    sens: SensFn,
    frames: FloatArray,
    uv: FloatArray,
    lengths: FloatArray,
    dM: FloatArray,
    unit: int,
    sigma: float,
    dM_std: FloatArray,
    whiten: FloatArray | None = None,
) -> PointSolution:
    """Force normal to the backbone at a *known* point σ of unit c (any c, unit 1 included).

    With the point given (from imaging, a scene model, or a bench fixture), the
    2(c+1) equations of units 1…c fix the two normal force components by linear
    least squares, so the torque about o_(c−1) is observable even for c = 1.
    whiten (N, 2, 2): as in :func:`solve_point_force`.
    """
    rows = slice(0, unit + 1)
    W = _whitening(dM_std, whiten)[rows]
    y = np.einsum("kab,kb->ka", W, dM[rows]).reshape(-1)
    s = sens(unit, sigma)
    E, p_c = _normal_basis(frames, uv, lengths, unit, sigma)
    A = np.einsum("kab,kbc->kac", W, s.dM_dF[rows] @ E).reshape(-1, 2)
    f = np.linalg.lstsq(A, y, rcond=None)[0]
    r = A @ f - y
    force = E @ f
    torque = np.cross(p_c - frames[unit, :3, 3], force)
    return PointSolution(force, float(sigma), 0.0, torque, float(r @ r), 1)
