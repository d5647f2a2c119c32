"""The virtual environment's plant: the runtime's quasi-static plant and scene, shared.

Interface (what the runner needs)::

    plant.step(q_setpoint) -> PlantOutput(tensions (N, 3) N, truth_loads, in_contact, q)

The study has no plant of its own: a study scene becomes a runtime scene
(:func:`runtime_scene`: the start joint variables, the driven unit selected, the sphere
placed with the runtime's ``[obstacles.touch]``), and :class:`RuntimePlant` drives the
runtime's :class:`cathsense.runtime.plants.QuasiStaticPlant` the way the 1 kHz loop
does: the set-point q becomes motor angles θ = motor_angles(q, T_free(q)) (free-space
cable-stretch compensation); the motors hold θ, the cables stretch under the contact's
extra tension, so a contact pushes the robot back (docs/runtime.md); the plant answers the
tensions (plus optional Gaussian reading noise, clipped at zero) and the joint variables
it settled at. Each study step is quasi-static (PHYSICS.md §4, Assumption 2): the plant
is called until its joint variables settle. The contact search is the runtime's
(:func:`cathsense.runtime.scene.contact_loads`); the truth is the loads themselves, and
:func:`truth_torque` gives their moment about o_(c−1) (the "true torque" of PHYSICS.md §4b).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np

from cathsense.kinematics import arc_points, forward, motor_angles
from cathsense.robot import Robot
from cathsense.statics import PointLoad, QuasiStaticModel
from cathsense.study.definition import Scene
from cathsense.util.types import FloatArray


class PlantOutput(NamedTuple):
    tensions: FloatArray  # (N, 3) N, what the motors read (noisy)
    truth_loads: list[PointLoad]
    in_contact: bool
    q: FloatArray  # (N, 2) rad, the joint variables the robot is at (the loop's measured q)
    motor_rad: FloatArray  # (N, 3) the motor set-points that held it


class Plant(Protocol):
    """What the study runner drives: one call per control step with the set-point q."""

    robot: Robot

    def step(self, q: FloatArray) -> PlantOutput: ...


def runtime_scene(scene: Scene, robot: Robot) -> Any:
    """The study scene as a :class:`cathsense.runtime.scene.Scene`: the start joint
    variables, the driven unit selected, and the sphere placed with the runtime's own
    ``[obstacles.touch]`` (its surface ``depth_mm`` into the backbone's surface at
    ``contact_sigma`` of the unit, pushing along ``normal_deg``)."""
    from cathsense.runtime.scene import parse_scene

    rows = ", ".join(f"[{a!r}, {b!r}]" for a, b in scene.q_deg)
    text = (
        f"name = {json.dumps(scene.name)}\n"
        f'description = "study scene {scene.name}"\n'
        "[start]\n"
        f"q_deg = [{rows}]\n"
        f"selected_unit = {scene.contact_unit}\n"
        "[[obstacles]]\n"
        'type = "sphere"\n'
        f"radius_mm = {scene.obstacle_radius_mm!r}\n"
        f"stiffness_N_per_mm = {scene.stiffness_N_per_mm!r}\n"
        "[obstacles.touch]\n"
        f"unit = {scene.contact_unit}\n"
        f"sigma = {scene.contact_sigma!r}\n"
        f"normal_deg = {scene.normal_deg!r}\n"
        f"depth_mm = {scene.depth_mm!r}\n"
    )
    return parse_scene(text, robot, source=f"<study scene {scene.name}>")


def truth_torque(robot: Robot, q: FloatArray, loads: Sequence[PointLoad]) -> FloatArray:
    """Per unit, the moment (3,) N·m in frame {0} about o_(i−1) of the loads on unit i; (N, 3)."""
    frames = forward(robot, q)
    out = np.zeros((robot.n_units, 3))
    for ld in loads:
        p = arc_points(robot, q, ld.unit, [ld.sigma], frames)[0, :3, 3]
        out[ld.unit] += ld.moment + np.cross(p - frames[ld.unit, :3, 3], ld.force)
    return out


class RuntimePlant:
    """The runtime's quasi-static plant driven by set-points (see the module docstring).

    robot; scene: a runtime scene (:func:`runtime_scene`); tension_noise_N: std of the
    reading noise (0 = exact); rng: its generator; settle_tol_rad / max_calls: a step calls
    the plant until q moves less than ``settle_tol_rad`` between calls (at most
    ``max_calls``).
    """

    def __init__(
        self,
        robot: Robot,
        scene: Any,
        tension_noise_N: float = 0.0,
        rng: np.random.Generator | None = None,
        settle_tol_rad: float = 1e-6,
        max_calls: int = 20,
    ) -> None:
        from cathsense.runtime.plants import QuasiStaticPlant as _RuntimeQuasiStatic

        self.robot = robot
        self.scene = scene
        self.plant = _RuntimeQuasiStatic(robot, scene)
        self.tension_noise_N = tension_noise_N
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.settle_tol_rad = settle_tol_rad
        self.max_calls = max_calls
        self._model = QuasiStaticModel(robot)

    def step(self, q: FloatArray) -> PlantOutput:
        qs = np.asarray(q, dtype=float)
        theta = motor_angles(self.robot, qs, self._model.tensions(qs))
        T, q_now = self.plant.tensions(theta)
        for _ in range(self.max_calls - 1):
            T, q_next = self.plant.tensions(theta)
            moved = float(np.max(np.abs(q_next - q_now)))
            q_now = q_next
            if moved < self.settle_tol_rad:
                break
        loads = self.plant.contacts(q_now)
        if self.tension_noise_N > 0.0:
            T = np.maximum(T + self.rng.normal(0.0, self.tension_noise_N, T.shape), 0.0)
        return PlantOutput(T, loads, bool(loads), q_now, theta)
