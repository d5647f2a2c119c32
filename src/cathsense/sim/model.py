"""Robot description → kernel parameters, and the options of the reference simulator."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from cathsense.kinematics import cable_free_lengths
from cathsense.robot import Robot

FloatArray = NDArray[np.float64]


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


@dataclass(frozen=True)
class KernelParams:
    """Packed arrays for :mod:`cathsense.sim.shoot` (see its docstring)."""

    up: FloatArray  # (N, 10)
    phi: FloatArray  # (N, 3)
    rm: FloatArray  # (N, 3, 3)
    sc: FloatArray  # (6,)
    fd: FloatArray  # (3,)
    free_length: FloatArray  # (N, 3) cable length drum→termination, straight and unloaded


def kernel_params(robot: Robot, opt: SimOptions) -> KernelParams:
    N = robot.n_units
    up = np.zeros((N, 10))
    rm = np.zeros((N, 3, 3))
    for i, u in enumerate(robot.units):
        nu = u.poisson_ratio
        kappa = 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)  # Timoshenko shear coefficient, solid circle
        if u.backbone_inner_diameter > 0:
            kappa = 0.5  # thin-walled tube
        ga = kappa * u.shear_modulus * u.area * opt.shear_extension_scale
        ea = u.youngs_modulus * u.area * opt.shear_extension_scale
        up[i, 0:3] = (u.bending_stiffness, u.bending_stiffness, u.torsional_stiffness)
        up[i, 3:6] = (ga, ga, ea)
        up[i, 6] = u.hole_radius
        up[i, 7] = math.nan
        up[i, 8] = u.length
        rm[i, :, 0] = u.hole_radius * np.cos(u.hole_angles)
        rm[i, :, 1] = u.hole_radius * np.sin(u.hole_angles)
    Lt = robot.total_length
    fs = float(robot.bending_stiffness.min()) / Lt**2
    cab = robot.cables
    sc = np.array(
        [fs, Lt, cab.min_tension, cab.axial_stiffness, cab.routed_length, opt.friction_mu_kinetic]
    )
    fd = np.zeros(3)
    if opt.gravity and robot.gravity is not None:
        fd = robot.gravity.linear_density_kg_m * np.asarray(robot.gravity.vector_m_s2, float)
    free = np.repeat(cable_free_lengths(robot)[:, None], 3, axis=1)
    return KernelParams(up, robot.hole_angles, rm, sc, fd, free)
