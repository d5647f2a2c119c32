"""Checks A and B (PHYSICS.md §6): free-space driving forces, fast model vs reference.

The article's FEM had real guide disks, so both use the reference's discrete-disk tendon
path. A sweeps β at α = 0 and scores the pulling cable; B sweeps α at β = 30° and scores
every cable.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from cathsense.reproduce._common import Progress, noop
from cathsense.robot import Robot
from cathsense.sim import SimOptions, Simulator
from cathsense.statics import QuasiStaticModel
from cathsense.util.types import FloatArray


def _free_space_case(sim: Simulator, model: QuasiStaticModel, q: FloatArray) -> dict[str, Any]:
    ref = sim.solve_joints(q).tensions_N[0]
    fast = model.tensions(q)[0]
    err = np.abs(fast - ref) / ref * 100.0
    return {
        "alpha_deg": math.degrees(q[0, 0]),
        "beta_deg": math.degrees(q[0, 1]),
        "reference_N": ref.tolist(),
        "model_N": fast.tolist(),
        "error_pct": err.tolist(),
    }


def _disk_options(options: SimOptions) -> SimOptions:
    """The article's FEM had real guide disks: A and B use discrete-disk tendon paths."""
    return replace(options, tendon_path="disks")


def check_A(robot: Robot, options: SimOptions, progress: Progress = noop) -> dict[str, Any]:
    """α = 0, β 0…90°: driving force, fast model vs reference (joints hold, disk paths)."""
    sim, model = Simulator(robot, _disk_options(options)), QuasiStaticModel(robot)
    cases = []
    for beta in np.linspace(0.0, 90.0, 19):
        c = _free_space_case(sim, model, np.array([[0.0, math.radians(beta)]]))
        # the driving force is the pulling cable's (cable 1 at φ = 0 for α = 0)
        c["driving_error_pct"] = c["error_pct"][0]
        cases.append(c)
        progress(1)
    return {
        "max_error_pct": max(c["driving_error_pct"] for c in cases),
        "tendon_path": "disks",
        "cases": cases,
    }


def check_B(robot: Robot, options: SimOptions, progress: Progress = noop) -> dict[str, Any]:
    """β = 30°, α 0…360°: every cable's force, fast model vs reference (disk paths)."""
    sim, model = Simulator(robot, _disk_options(options)), QuasiStaticModel(robot)
    cases = []
    for alpha in np.arange(0.0, 360.0, 15.0):
        cases.append(
            _free_space_case(sim, model, np.array([[math.radians(alpha), math.radians(30.0)]]))
        )
        progress(1)
    return {
        "max_error_pct": max(max(c["error_pct"]) for c in cases),
        "tendon_path": "disks",
        "cases": cases,
    }
