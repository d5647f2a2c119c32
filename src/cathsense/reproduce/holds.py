"""Cable-length hold on the reference simulator, for checks C and D.

What a position-controlled robot holds is each unit's cable lengths (PHYSICS.md §4):
under a load, the cables' differential pulls keep their free-space values. The
reference's ``joints`` hold holds something else, each end disk's axis relative to its
base disk. The two agree until the backbone twists, and a NiTi backbone twists under
every load with a component along it (by 15–30° at 60 N·mm). So C and D hold the
cables, and this module does it on top of the reference's ``tensions`` hold, which is
left untouched: a quasi-Newton search over the end-disk targets of the reference's
``joints`` hold (its pretension policy unchanged) until each cable's path length inside
the robot gives back the held joint variables.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import q_from_uv, uv_from_pulls, uv_from_q
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimResult, Simulator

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
    tol_rad: float = 1e-10,
    max_iter: int = 40,
) -> SimResult:
    """Reference equilibrium with every cable's length held at joint variables q (N, 2).

    Searches the end-disk joint variables q' of the reference's ``joints`` hold whose
    cable lengths encode q: without torsion q' = q, so the search starts there, with
    the identity as its Jacobian, refined by Broyden's rule.
    """
    n = sim.robot.n_units
    target = uv_from_q(q).ravel()
    x = target.copy()
    J = np.eye(2 * n)
    res = sim.solve_joints(q_from_uv(x.reshape(n, 2)), loads=loads)
    r = held_uv(sim.robot, res).ravel() - target
    for _ in range(max_iter):
        if float(np.max(np.abs(r))) < tol_rad:
            return res
        step = -np.linalg.solve(J, r)
        x = x + step
        res = sim.solve_joints(q_from_uv(x.reshape(n, 2)), loads=loads)
        r_new = held_uv(sim.robot, res).ravel() - target
        J += np.outer(r_new - r - J @ step, step) / float(step @ step)
        r = r_new
    raise HoldError(f"cable-length hold: |Δuv| = {float(np.max(np.abs(r))):.3g} rad left")
