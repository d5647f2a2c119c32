"""PHYSICS.md §4's finding (the mean form), measured on the reference rod (check C's extra).

A cable-held unit reads a point force at fraction σ as σ/2 of its torque about the unit's
base, where the article's eq. 19 assumes 1; an in-plane end moment reads differently with
the cables held than with the end disk held.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cathsense.estimation import ConstantCurvatureObservation
from cathsense.reproduce._common import eq19
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.statics import driving_moments


def finding_mean_form(robot: Robot, options: SimOptions) -> dict[str, Any]:
    """PHYSICS.md §4's finding, measured on the reference rod with the cables held.

    A straight unit held at its joint variables, a perpendicular force at fraction σ:
    the change of the cable moment over the base-origin torque is σ/2 (mean form),
    where the article's eq. 19 assumes 1. Also a pure moment ⊥ z in the bending
    plane at β = 30°: the fraction the cables read with the cables held, and with
    the end disk held instead (the reference's ``joints`` hold).
    """
    sim = Simulator(robot, options)
    q0 = np.array([[0.0, 1e-9]])
    free = solve_cables_held(sim, q0)
    rows = []
    for sigma in (0.25, 0.5, 0.75, 1.0):
        F = np.array([0.1, 0.0, 0.0])
        res = solve_cables_held(sim, q0, (PointLoad(0, sigma, force=F),))
        dM = driving_moments(robot, res.tensions_N) - driving_moments(robot, free.tensions_N)
        base = float(np.linalg.norm(res.loads[0].torque_about_unit_base_Nm[0]))
        rows.append(
            {"sigma": sigma, "ratio": float(np.linalg.norm(dM[0])) / base, "mean_form": sigma / 2}
        )
    q30 = np.radians(np.array([[0.0, 30.0]]))
    N = 0.005 * np.array([1.0, 0.0, 0.0])  # ⊥ z_0, in the bending plane of α = 0
    read = {}
    for hold in ("cables", "end-disk"):
        solve = (
            (lambda loads: solve_cables_held(sim, q30, loads))
            if hold == "cables"
            else (lambda loads: sim.solve_joints(q30, loads=loads))
        )
        dM = driving_moments(robot, solve((PointLoad(0, 1.0, moment=N),)).tensions_N)
        dM = dM - driving_moments(robot, solve(()).tensions_N)
        read[hold] = float(np.linalg.norm(eq19(robot, q30, dM, 0))) / float(np.linalg.norm(N))
    cc = ConstantCurvatureObservation(robot).sensitivity(q30, 0, 1.0).apply(np.zeros(3), N)
    cc_read = float(np.linalg.norm(cc[0])) / float(np.linalg.norm(N))
    return {
        "point_force_ratio": rows,
        "in_plane_moment_read": read["cables"],
        "in_plane_moment_read_end_disk_held": read["end-disk"],
        "in_plane_moment_cc_mean": cc_read,
    }
