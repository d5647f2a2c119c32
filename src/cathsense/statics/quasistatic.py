"""Quasi-static balance of the units (PHYSICS.md §4, article eqs. 12–17).

Free space (exact for an inextensible backbone):
    K_i (β_i/L_i)(−sin α_i, cos α_i) = Σ_{k≥i} M_k
With external loads and the joint variables held (position control), the mean
over each unit's arc (eq. 17):
    K_i (β_i/L_i)(−sin α_i, cos α_i) = Σ_{k≥i} M_k + Q_i,
    Q_i = (1/L_i) ∫_unit i [m_ext(s)]_⊥ ds.
The article's base-evaluated form replaces Q_i by the moment at o_(i−1); it is
kept selectable (``form="base"``) for comparison.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from cathsense._kernels import mean as mk
from cathsense.kinematics import forward, uv_from_q
from cathsense.robot import Robot
from cathsense.statics.cables import driving_moments, tensions_from_moments
from cathsense.statics.loads import PointLoad, gravity_loads
from cathsense.util.types import FloatArray

LoadForm = Literal["mean", "base"]

GL_ORDER = 12
_x, _w = np.polynomial.legendre.leggauss(GL_ORDER)
GL_NODES = np.ascontiguousarray(0.5 * (_x + 1.0))
GL_WEIGHTS = np.ascontiguousarray(0.5 * _w)


def form_code(form: LoadForm) -> int:
    if form == "mean":
        return mk.FORM_MEAN
    if form == "base":
        return mk.FORM_BASE
    raise ValueError(f"load form must be 'mean' or 'base', got {form!r}")


def _single_q(robot: Robot, q: ArrayLike) -> FloatArray:
    qa = np.asarray(q, dtype=float)
    if qa.shape != (robot.n_units, 2):
        raise ValueError(f"q must have shape ({robot.n_units}, 2), got {qa.shape}")
    return qa


def load_moments(
    robot: Robot, q: ArrayLike, loads: Sequence[PointLoad], form: LoadForm = "mean"
) -> FloatArray:
    """Q_i of all ``loads`` as each unit's cables feel them; q (N, 2) → (N, 2) N·m."""
    qa = _single_q(robot, q)
    if not loads:
        return np.zeros((robot.n_units, 2))
    for ld in loads:
        if not 0 <= ld.unit < robot.n_units:
            raise ValueError(f"PointLoad.unit {ld.unit} outside 0…{robot.n_units - 1}")
    return mk.load_moments_kernel(
        forward(robot, qa),
        np.ascontiguousarray(uv_from_q(qa)),
        robot.lengths,
        np.array([ld.unit for ld in loads], dtype=np.int64),
        np.array([ld.sigma for ld in loads], dtype=float),
        np.array([ld.force for ld in loads], dtype=float),
        np.array([ld.moment for ld in loads], dtype=float),
        form_code(form),
        GL_NODES,
        GL_WEIGHTS,
    )


def elastic_moments(robot: Robot, q: ArrayLike) -> FloatArray:
    """K_i·κ_i·(−sin α_i, cos α_i) = (K_i/L_i)·(−v_i, u_i); q (..., N, 2) → (..., N, 2)."""
    uv = uv_from_q(q)
    k = (robot.bending_stiffness / robot.lengths)[:, None]
    return k * np.stack([-uv[..., 1], uv[..., 0]], axis=-1)


def cumulative_to_unit(S: FloatArray) -> FloatArray:
    """M_i = S_i − S_(i+1) from S_i = Σ_{k≥i} M_k; (..., N, 2) → (..., N, 2)."""
    M = S.copy()
    M[..., :-1, :] -= S[..., 1:, :]
    return M


def unit_to_cumulative(M: FloatArray) -> FloatArray:
    """S_i = Σ_{k≥i} M_k; (..., N, 2) → (..., N, 2)."""
    return np.flip(np.cumsum(np.flip(M, axis=-2), axis=-2), axis=-2)


def joints_from_tensions(robot: Robot, tensions: ArrayLike) -> FloatArray:
    """Free-space joint variables that cable tensions (..., N, 3) produce → (..., N, 2)."""
    S = unit_to_cumulative(driving_moments(robot, tensions))
    scale = (robot.lengths / robot.bending_stiffness)[:, None]
    uv = scale * np.stack([S[..., 1], -S[..., 0]], axis=-1)
    beta = np.hypot(uv[..., 0], uv[..., 1])
    alpha = np.where(beta > 0, np.arctan2(uv[..., 1], uv[..., 0]), 0.0)
    return np.stack([alpha, beta], axis=-1)


def handed_wrenches(
    robot: Robot, q: ArrayLike, tensions: ArrayLike, loads: Sequence[PointLoad] = ()
) -> tuple[FloatArray, FloatArray]:
    """Backbone force and moment at each unit's base, in frame {i−1} (eq. 16, recursion N → 1).

    The distal free body of the cut at o_(i−1) is held by the backbone, the
    cables of units ≥ i crossing the cut (each a pull −T·z at its hole), and
    the external loads distal of the cut. Returns (force, moment), each (N, 3):
    what the proximal part exerts on the distal part.
    """
    qa = _single_q(robot, q)
    T = np.asarray(tensions, dtype=float)
    frames = forward(robot, qa)
    n = robot.n_units
    # external wrench (frame {0}) handed to the base of each unit, about o_(i−1)
    f_ext = np.zeros((n + 1, 3))
    m_ext = np.zeros((n + 1, 3))
    by_unit: list[list[PointLoad]] = [[] for _ in range(n)]
    for ld in loads:
        by_unit[ld.unit].append(ld)
    uv = np.ascontiguousarray(uv_from_q(qa))
    pose = np.empty((4, 4))
    for i in range(n - 1, -1, -1):
        o_i = frames[i, :3, 3]
        # hand on the distal unit's load: shift the moment from o_i to o_(i−1)
        f_ext[i] = f_ext[i + 1]
        m_ext[i] = m_ext[i + 1] + np.cross(frames[i + 1, :3, 3] - o_i, f_ext[i + 1])
        for ld in by_unit[i]:
            mk.point_pose(frames, uv, robot.lengths, i, ld.sigma, pose)
            f_ext[i] += ld.force
            m_ext[i] += ld.moment + np.cross(pose[:3, 3] - o_i, ld.force)
    M = driving_moments(robot, T)
    force = np.empty((n, 3))
    moment = np.empty((n, 3))
    for i in range(n):
        R = frames[i, :3, :3]
        cable_f = np.array([0.0, 0.0, -T[i:].sum()])
        cable_m = np.concatenate([M[i:].sum(axis=0), [0.0]])
        force[i] = -(cable_f + R.T @ f_ext[i])
        moment[i] = -(cable_m + R.T @ m_ext[i])
    return force, moment


@dataclass(frozen=True)
class QuasiStaticModel:
    """The fast model: driving moments and tensions that hold q against loads.

    form: "mean" (eq. 17, what position control holds) or "base" (the article's
    simplification). include_gravity lumps the backbone's weight onto point loads
    when the robot has a [gravity] table. min_tension overrides the pretension
    policy's minimum (default: the robot's cables.min_tension).
    """

    robot: Robot
    form: LoadForm = "mean"
    include_gravity: bool = True
    min_tension: float | None = None

    def all_loads(self, loads: Sequence[PointLoad] = ()) -> list[PointLoad]:
        extra = gravity_loads(self.robot) if self.include_gravity else []
        return [*loads, *extra]

    def moments(self, q: ArrayLike, loads: Sequence[PointLoad] = ()) -> FloatArray:
        """Driving moments M_i (N, 2) that hold q (N, 2) against ``loads``."""
        qa = _single_q(self.robot, q)
        S = elastic_moments(self.robot, qa)
        every = self.all_loads(loads)
        if every:
            S = S - load_moments(self.robot, qa, every, self.form)
        return cumulative_to_unit(S)

    def free_moments(self, q: ArrayLike) -> FloatArray:
        """Free-space driving moments, vectorised: q (..., N, 2) → (..., N, 2) (no loads)."""
        return cumulative_to_unit(elastic_moments(self.robot, q))

    def tensions(self, q: ArrayLike, loads: Sequence[PointLoad] = ()) -> FloatArray:
        """Cable tensions (N, 3) under the pretension policy."""
        return tensions_from_moments(self.robot, self.moments(q, loads), self.min_tension)
