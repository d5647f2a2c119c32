"""The options of the reference simulator (its kernel parameters: :mod:`cathsense.sim.problem`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class SimOptions:
    """Numerical and modelling options.

    steps_per_unit: RK4 steps per unit (global error ∝ steps⁻⁴; 24 keeps the shape within
    ~1e-8 of L at β = 90°, tests raise it for closed-form checks).
    shear_extension_scale: multiplies G·A and E·A (large → Kirchhoff rod, inextensible).
    gravity: apply the robot description's gravity (distributed dead load).
    tendon_path: "continuous" (cables follow the backbone, a distributed load; Rucker &
    Webster 2011) or "disks" (straight chords between the guide disks, point forces at the
    disks; see :mod:`cathsense.sim.disks`). With "disks", steps_per_unit is rounded up to a
    whole number of RK4 steps between two disks.
    tol: convergence threshold on the scaled residual (∞-norm).
    max_iter: Newton iterations before giving up.
    """

    steps_per_unit: int = 24
    shear_extension_scale: float = 1.0
    gravity: bool = False
    tol: float = 1e-11
    max_iter: int = 40
    tendon_path: Literal["continuous", "disks"] = "continuous"
    friction_mu_static: float = 0.0
    friction_mu_kinetic: float = 0.0
    shaft_wrap_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.steps_per_unit < 1:
            raise ValueError(f"steps_per_unit: must be >= 1 (got {self.steps_per_unit})")
        if not self.shear_extension_scale > 0:
            raise ValueError("shear_extension_scale: must be > 0")
        if not self.tol > 0:
            raise ValueError("tol: must be > 0")
        for name in ("friction_mu_static", "friction_mu_kinetic", "shaft_wrap_rad"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{name}: must be finite and >= 0 (got {val})")
        if self.friction_mu_kinetic > self.friction_mu_static:
            raise ValueError("friction_mu_kinetic: must not exceed friction_mu_static")
        if self.tendon_path not in ("continuous", "disks"):
            raise ValueError(
                f"tendon_path: must be 'continuous' or 'disks' (got {self.tendon_path!r})"
            )

    @property
    def friction(self) -> bool:
        return self.friction_mu_static > 0 or self.friction_mu_kinetic > 0
