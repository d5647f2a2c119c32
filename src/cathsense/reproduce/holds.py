"""Cable-length hold on the reference simulator, for checks C and D.

What a position-controlled robot holds is each unit's cable lengths (PHYSICS.md §4):
under a load, the cables' differential pulls keep their free-space values. The
reference's ``joints`` hold holds something else, each end disk's axis relative to its
base disk. The two agree until the backbone twists, and a NiTi backbone twists under
every load with a component along it (by 15–30° at 60 N·mm). So C and D hold the
cables, and this module does it on top of the reference's ``tensions`` hold, which is
left untouched: a quasi-Newton search over every unit's driving moment (the common
mode by the same pretension policy as the ``joints`` hold) until each cable's path
length inside the robot gives back the held joint variables.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import uv_from_pulls, uv_from_q
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimResult, Simulator
from cathsense.statics import QuasiStaticModel, tensions_from_moments

FloatArray = NDArray[np.float64]


class HoldError(RuntimeError):
    """The cable-length hold did not converge."""


def held_uv(robot: Robot, res: SimResult) -> FloatArray:
    """(u_i, v_i) (N, 2) that a result's cable path lengths encode (PHYSICS.md §2)."""
    straight = np.cumsum(robot.lengths)[:, None]
    return np.asarray(uv_from_pulls(robot, straight - res.cable_path_m))


def solve_cables_held(
    sim: Simulator,
    q: FloatArray,
    loads: tuple[PointLoad, ...] = (),
    M0: FloatArray | None = None,
    tol_rad: float = 1e-10,
    max_iter: int = 40,
) -> SimResult:
    """Reference equilibrium with every cable's length held at joint variables q (N, 2).

    M0 (N, 2): a starting guess of the driving moments (default: free space).
    """
    robot = sim.robot
    n = robot.n_units
    target = uv_from_q(q)
    M = QuasiStaticModel(robot).moments(q) if M0 is None else np.array(M0, float)
    # Jacobian d(uv)/dM of free space, (2N, 2N): a unit bends by the moments of every
    # cable crossing it, κ_i = Σ_{k≥i} M_k / K_i; refined by Broyden's rule
    J = np.zeros((2 * n, 2 * n))
    k = robot.lengths / robot.bending_stiffness
    for i in range(n):
        for j in range(i, n):
            # M = (M_x, M_y) about (x, y); uv = β(cos α, sin α) = L/K·(M_y, −M_x)
            J[2 * i, 2 * j + 1] = k[i]
            J[2 * i + 1, 2 * j] = -k[i]
    res = sim.solve_tensions(tensions_from_moments(robot, M), loads=loads)
    r = (held_uv(robot, res) - target).ravel()
    for _ in range(max_iter):
        if float(np.max(np.abs(r))) < tol_rad:
            return res
        step = -np.linalg.solve(J, r)
        M = M + step.reshape(n, 2)
        res = sim.solve_tensions(tensions_from_moments(robot, M), loads=loads)
        r_new = (held_uv(robot, res) - target).ravel()
        J += np.outer(r_new - r - J @ step, step) / float(step @ step)
        r = r_new
    raise HoldError(f"cable-length hold: |Δuv| = {float(np.max(np.abs(r))):.3g} rad left")
