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

from dataclasses import replace

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.kinematics import q_from_uv, uv_from_pulls, uv_from_q
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimResult, Simulator
from cathsense.sim.results import ConvergenceError, ImpossibleRequestError
from cathsense.util.types import FloatArray

MAX_STEP_RAD = 0.2
FAR_BRANCH_RAD = 1.5  # > any twist-induced gap seen (0.6 rad at 60 N·mm in D)


class HoldError(CathsenseError, RuntimeError):
    """The cable-length hold did not converge."""


def held_uv(robot: Robot, res: SimResult) -> FloatArray:
    """(u_i, v_i) (N, 2) that a result's cable path lengths encode (PHYSICS.md §2)."""
    straight = np.cumsum(robot.lengths)[:, None]
    return np.asarray(uv_from_pulls(robot, straight - res.cable_path_m))


def _joints(sim: Simulator, uv: FloatArray, loads: tuple[PointLoad, ...]) -> SimResult:
    """The reference's joints hold at end-disk (u, v). Where the warm start fails or lands
    on a far branch, the loads are ramped up from the free shape, each step warm from the
    last (the reference's own cold continuation ramps the actuation too, and can miss a
    branch)."""
    q = q_from_uv(uv)
    try:
        res = sim.solve_joints(q, loads=loads)
        # a warm start can land on a far branch (cables decoding to a unit wound round
        # several times): twist moves the decoded joints by tenths of a radian, not this
        if float(np.max(np.abs(held_uv(sim.robot, res) - uv))) < FAR_BRANCH_RAD:
            return res
    except ConvergenceError:
        pass
    ramped = sim.solve_joints(q, warm=False)
    for t in (0.25, 0.5, 0.75, 1.0):
        scaled = tuple(replace(ld, force=ld.force * t, moment=ld.moment * t) for ld in loads)
        ramped = sim.solve_joints(q, loads=scaled)
    return ramped


def solve_cables_held(
    sim: Simulator,
    q: FloatArray,
    loads: tuple[PointLoad, ...] = (),
    tol_rad: float = 1e-7,
    max_iter: int = 40,
) -> SimResult:
    """Reference equilibrium with every cable's length held at joint variables q (N, 2).

    Searches the end-disk joint variables q' of the reference's ``joints`` hold whose
    cable lengths encode q: without torsion q' = q, so the search starts there, with
    the identity as its Jacobian, refined by Broyden's rule. tol_rad: the (u, v)
    residual accepted; even in free space the reference's path lengths encode its
    end-disk q only to ~2e-8 rad (shear and extension), a floor a secant must not chase
    (1e-7 rad changes ΔM by ~1e-5 N·mm).
    """
    try:
        return _search(sim, q, loads, tol_rad, max_iter)
    except (ImpossibleRequestError, np.linalg.LinAlgError) as exc:
        # the search left the joint range, or its secant collapsed: no held equilibrium found
        raise HoldError(f"cable-length hold: {exc}") from exc


def _search(
    sim: Simulator, q: FloatArray, loads: tuple[PointLoad, ...], tol_rad: float, max_iter: int
) -> SimResult:
    n = sim.robot.n_units
    target = uv_from_q(q).ravel()
    x = target.copy()
    J = np.eye(2 * n)
    res = _joints(sim, x.reshape(n, 2), loads)
    r = held_uv(sim.robot, res).ravel() - target
    for _ in range(max_iter + 1):
        if float(np.max(np.abs(r))) < tol_rad:
            return res
        if _ == max_iter:
            break
        step = -np.linalg.solve(J, r)
        big = float(np.max(np.abs(step)))
        if big > MAX_STEP_RAD:  # a secant gone astray must not throw the target past a limit
            step *= MAX_STEP_RAD / big
        x = x + step
        res = _joints(sim, x.reshape(n, 2), loads)
        r_new = held_uv(sim.robot, res).ravel() - target
        J += np.outer(r_new - r - J @ step, step) / float(step @ step)
        r = r_new
    raise HoldError(f"cable-length hold: |Δuv| = {float(np.max(np.abs(r))):.3g} rad left")
