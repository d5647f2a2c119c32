"""The virtual environment's plant: a position-controlled robot against compliant tissue.

Interface (what the runner needs; the runtime / Cosserat plant can replace this one)::

    plant.step(q) -> PlantOutput(tensions (N, 3) N, truth_loads list[PointLoad], in_contact)

The quasi-static plant here: the motors hold the joint variables q (N, 2) rad
(PHYSICS.md §4, Assumption 2), spherical obstacles push on the backbone with a
penalty force k·depth along the sphere's outward normal, applied at each unit's
deepest point, and the cables hold q against those loads with the mean-form
tensions of :class:`cathsense.statics.QuasiStaticModel` (plus optional Gaussian
reading noise, clipped at zero so no tension is negative). The truth is the loads
themselves; :func:`truth_torque` gives their moment about o_(c−1) (the "true
torque" of PHYSICS.md §4b). Frictionless contact; the backbone is treated as a
line (its radius is absorbed in the obstacle radius).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import arc_points, forward
from cathsense.robot import Robot
from cathsense.statics import PointLoad, QuasiStaticModel

FloatArray = NDArray[np.float64]


class PlantOutput(NamedTuple):
    tensions: FloatArray  # (N, 3) N, what the motors read
    truth_loads: list[PointLoad]
    in_contact: bool


class Plant(Protocol):
    """What the study runner drives: one call per control step."""

    robot: Robot

    def step(self, q: FloatArray) -> PlantOutput: ...


@dataclass(frozen=True)
class SphereObstacle:
    """Compliant sphere: centre (3,) m in frame {0}, radius m, penalty stiffness N/m."""

    centre: FloatArray
    radius: float
    stiffness: float

    def __post_init__(self) -> None:
        c = np.asarray(self.centre, dtype=float).reshape(3)
        object.__setattr__(self, "centre", c)
        if not np.all(np.isfinite(c)):
            raise ValueError("SphereObstacle.centre must be finite")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"SphereObstacle.radius must be > 0, got {self.radius}")
        if not (math.isfinite(self.stiffness) and self.stiffness > 0):
            raise ValueError(f"SphereObstacle.stiffness must be > 0, got {self.stiffness}")


def obstacle_for_contact(
    robot: Robot,
    q: FloatArray,
    unit: int,
    sigma: float,
    normal_angle: float,
    depth: float,
    radius: float,
    stiffness: float,
) -> SphereObstacle:
    """A sphere that penetrates ``depth`` m into the backbone at fraction ``sigma`` of
    ``unit`` (0-based) at joint variables q (N, 2), pushing along the cross-section
    direction at ``normal_angle`` rad from that section's x axis."""
    pose = arc_points(robot, q, unit, [sigma])[0]
    n = pose[:3, :3] @ np.array([math.cos(normal_angle), math.sin(normal_angle), 0.0])
    return SphereObstacle(pose[:3, 3] - (radius - depth) * n, radius, stiffness)


def truth_torque(robot: Robot, q: FloatArray, loads: Sequence[PointLoad]) -> FloatArray:
    """Per unit, the moment (3,) N·m in frame {0} about o_(i−1) of the loads on unit i; (N, 3)."""
    frames = forward(robot, q)
    out = np.zeros((robot.n_units, 3))
    for ld in loads:
        p = arc_points(robot, q, ld.unit, [ld.sigma], frames)[0, :3, 3]
        out[ld.unit] += ld.moment + np.cross(p - frames[ld.unit, :3, 3], ld.force)
    return out


@dataclass
class QuasiStaticPlant:
    """The quasi-static plant (see the module docstring).

    samples_per_unit: grid on which each unit's deepest point is searched before a
    parabolic refinement; tension_noise_N: std of the reading noise (0 = exact);
    rng: its generator.
    """

    robot: Robot
    obstacles: Sequence[SphereObstacle]
    tension_noise_N: float = 0.0
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    samples_per_unit: int = 41

    def __post_init__(self) -> None:
        self._model = QuasiStaticModel(self.robot)
        self._sig = np.linspace(0.0, 1.0, self.samples_per_unit)

    def contacts(self, q: FloatArray) -> list[PointLoad]:
        """The obstacles' loads on the backbone at joint variables q (N, 2)."""
        frames = forward(self.robot, q)
        loads: list[PointLoad] = []
        for ob in self.obstacles:
            for i in range(self.robot.n_units):
                pts = arc_points(self.robot, q, i, self._sig, frames)[:, :3, 3]
                depth = ob.radius - np.linalg.norm(pts - ob.centre, axis=1)
                k = int(np.argmax(depth))
                if depth[k] <= 0.0:
                    continue
                sigma = self._refine(q, frames, i, k, depth, ob)
                p = arc_points(self.robot, q, i, [sigma], frames)[0, :3, 3]
                r = p - ob.centre
                dist = float(np.linalg.norm(r))
                d = ob.radius - dist
                if d <= 0.0 or dist == 0.0:
                    continue
                loads.append(PointLoad(i, sigma, force=ob.stiffness * d * r / dist))
        return loads

    def _refine(
        self,
        q: FloatArray,
        frames: FloatArray,
        unit: int,
        k: int,
        depth: FloatArray,
        ob: SphereObstacle,
    ) -> float:
        # parabola through the best grid point and its neighbours (the depth is smooth in σ)
        sig = self._sig
        if k == 0 or k == len(sig) - 1:
            return float(sig[k])
        a, b, c = depth[k - 1], depth[k], depth[k + 1]
        den = a - 2.0 * b + c
        if den >= 0.0:
            return float(sig[k])
        h = sig[1] - sig[0]
        return float(np.clip(sig[k] + 0.5 * h * (a - c) / den, 0.0, 1.0))

    def step(self, q: FloatArray) -> PlantOutput:
        qa = np.asarray(q, dtype=float)
        loads = self.contacts(qa)
        T = self._model.tensions(qa, loads)
        if self.tension_noise_N > 0.0:
            T = np.maximum(T + self.rng.normal(0.0, self.tension_noise_N, T.shape), 0.0)
        return PlantOutput(T, loads, bool(loads))
