"""External loads: point wrenches on the backbone, and gravity lumped onto them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cathsense.robot import Robot
from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class PointLoad:
    """A force (N) and moment (N·m), both in frame {0}, at arc fraction ``sigma`` of ``unit``.

    unit is a 0-based index (unit 1 of PHYSICS.md is 0); sigma ∈ [0, 1].
    """

    unit: int
    sigma: float
    force: FloatArray = field(default_factory=lambda: np.zeros(3))
    moment: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", np.asarray(self.force, dtype=float).reshape(3))
        object.__setattr__(self, "moment", np.asarray(self.moment, dtype=float).reshape(3))
        if not 0.0 <= self.sigma <= 1.0:
            raise ValueError(f"PointLoad.sigma must lie in [0, 1], got {self.sigma}")
        if not (np.all(np.isfinite(self.force)) and np.all(np.isfinite(self.moment))):
            raise ValueError("PointLoad.force and .moment must be finite")


def gravity_loads(robot: Robot, points_per_unit: int = 16) -> list[PointLoad]:
    """Gravity of the backbone lumped onto ``points_per_unit`` midpoints of each unit.

    The midpoint rule is second-order accurate in 1/points_per_unit. Returns []
    when the robot has no [gravity] table or zero linear density.
    """
    g = robot.gravity
    if g is None or g.linear_density_kg_m == 0.0:
        return []
    vec = np.asarray(g.vector_m_s2, dtype=float)
    out = []
    for i, L in enumerate(robot.lengths):
        w = g.linear_density_kg_m * L / points_per_unit
        for k in range(points_per_unit):
            out.append(PointLoad(i, (k + 0.5) / points_per_unit, force=w * vec))
    return out
