"""Nonlinear refinement of the contact estimate with the torsion model (twist_model).

Starts from the linear constant-curvature solve and runs Gauss–Newton on the
same hypotheses (pure end-disk moment; point force normal to the backbone)
with the nonlinear forward model of :mod:`cathsense.estimation.twist_model`
and a finite-difference Jacobian. Offline / low-rate use (milliseconds per
estimate); the 1 kHz loop keeps the linear solve.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.estimation.twist_model import Load, solve_twist
from cathsense.kinematics import arc_points, forward
from cathsense.robot import Robot

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TwistEstimate:
    """torque_base (3,) = the pure-moment estimate, or the torque about o_(c−1) for a force;
    force_base (3,) and sigma for the point hypothesis (zeros/NaN-free otherwise)."""

    torque_base: FloatArray
    force_base: FloatArray
    sigma: float
    cost: float
    iterations: int


def _gauss_newton(
    resid: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    scale: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    max_iter: int = 20,
) -> tuple[FloatArray, float, int]:
    """Levenberg–Marquardt with a forward-difference Jacobian, steps clipped to bounds."""
    x = x0.copy()
    r = resid(x)
    lam = 1e-3
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - reported
        J = np.empty((r.size, x.size))
        for k in range(x.size):
            h = 1e-6 * scale[k]
            xp = x.copy()
            xp[k] += h
            J[:, k] = (resid(xp) - r) / h
        A = J.T @ J
        g = J.T @ r
        accepted = False
        for _ in range(12):
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-300), g)
            x_new = np.clip(x + step, lower, upper)
            r_new = resid(x_new)
            if r_new @ r_new < r @ r:
                accepted = True
                lam = max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
        if not accepted:
            break
        done = np.all(np.abs(x_new - x) <= 1e-10 * scale)
        x, r = x_new, r_new
        if done:
            break
    return x, float(r @ r), it


def refine_moment(
    robot: Robot,
    q: FloatArray,
    tensions: FloatArray,
    dM: FloatArray,
    unit: int,
    n0: FloatArray,
    dM_std: FloatArray,
) -> TwistEstimate:
    """Pure moment ⊥ z_(c−1) at unit c's end disk; n0 (2,) the linear estimate in frame {c−1}."""
    R = forward(robot, q)[unit, :3, :2]
    free = solve_twist(robot, q, tensions, []).moments
    w = 1.0 / dM_std

    # the pure-moment hypothesis is scored on S_c = ΔM_c alone, as the linear solve is:
    # proximal units carry model error of their own (non-circular bending) that would
    # otherwise pull the two unknowns
    def resid(n: FloatArray) -> FloatArray:
        st = solve_twist(robot, q, tensions, [Load(unit, 1.0, np.zeros(3), R @ n)])
        return (st.moments[unit] - free[unit] - dM[unit]) * w[unit]

    s = max(float(np.linalg.norm(n0)), 1e-6)
    big = np.full(2, np.inf)
    n, cost, it = _gauss_newton(resid, np.asarray(n0, float), np.full(2, s), -big, big)
    return TwistEstimate(R @ n, np.zeros(3), 1.0, cost, it)


def refine_point(
    robot: Robot,
    q: FloatArray,
    tensions: FloatArray,
    dM: FloatArray,
    unit: int,
    force0: FloatArray,
    sigma0: float,
    dM_std: FloatArray,
) -> TwistEstimate:
    """Force ⟂ backbone at σ on unit c ≥ 2, from the linear estimate (force0 (3,), sigma0)."""
    frames = forward(robot, q)
    free = solve_twist(robot, q, tensions, []).moments
    w = 1.0 / dM_std

    def basis(sigma: float) -> FloatArray:
        return arc_points(robot, q, unit, np.array([sigma]), frames)[0, :3, :2]

    def resid(x: FloatArray) -> FloatArray:
        F = basis(float(x[2])) @ x[:2]
        st = solve_twist(robot, q, tensions, [Load(unit, float(x[2]), F, np.zeros(3))])
        return ((st.moments - free - dM) * w[:, None]).reshape(-1)

    f0 = basis(sigma0).T @ force0
    s = max(float(np.linalg.norm(f0)), 1e-6)
    x0 = np.array([f0[0], f0[1], sigma0])
    lo = np.array([-np.inf, -np.inf, 1e-3])
    hi = np.array([np.inf, np.inf, 1.0])
    x, cost, it = _gauss_newton(resid, x0, np.array([s, s, 1.0]), lo, hi)
    sigma = float(x[2])
    F = basis(sigma) @ x[:2]
    st = solve_twist(robot, q, tensions, [Load(unit, sigma, F, np.zeros(3))])
    p = arc_points(robot, q, unit, np.array([sigma]), st.frames)[0, :3, 3]
    torque = np.cross(p - st.frames[unit, :3, 3], F)
    return TwistEstimate(torque, F, sigma, cost, it)
