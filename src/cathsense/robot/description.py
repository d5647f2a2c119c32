"""Robot description: frozen dataclasses in SI units (PHYSICS.md §1).

Every field is SI (m, Pa, rad, N) unless its name says otherwise. The TOML
contract (mm, GPa, deg) is translated in :mod:`cathsense.robot.loader`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class Unit:
    """One bending unit: NiTi backbone, guide disks and three cables."""

    length: float
    backbone_diameter: float
    backbone_inner_diameter: float
    youngs_modulus: float
    poisson_ratio: float
    disks: int
    disk_diameter: float
    disk_thickness: float
    hole_radius: float
    hole_offset: float
    beta_max: float

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def area(self) -> float:
        return math.pi / 4.0 * (self.backbone_diameter**2 - self.backbone_inner_diameter**2)

    @property
    def second_moment(self) -> float:
        """Area moment of inertia I of the (tube) cross-section."""
        return math.pi / 64.0 * (self.backbone_diameter**4 - self.backbone_inner_diameter**4)

    @property
    def polar_moment(self) -> float:
        return 2.0 * self.second_moment

    @property
    def bending_stiffness(self) -> float:
        """K = E·I in N·m²."""
        return self.youngs_modulus * self.second_moment

    @property
    def torsional_stiffness(self) -> float:
        """G·J in N·m²."""
        return self.shear_modulus * self.polar_moment

    @property
    def hole_angles(self) -> FloatArray:
        """φ_ij of the three cables, shape (3,)."""
        return np.asarray(self.hole_offset + np.arange(3) * (2.0 * math.pi / 3.0), dtype=np.float64)


@dataclass(frozen=True)
class Cables:
    diameter: float
    youngs_modulus: float
    routed_length: float
    min_tension: float

    @property
    def area(self) -> float:
        return math.pi / 4.0 * self.diameter**2

    @property
    def axial_stiffness(self) -> float:
        """E·A of one cable, N."""
        return self.youngs_modulus * self.area


@dataclass(frozen=True)
class Actuation:
    drum_radius: float
    gear_ratio: float
    efficiency: float
    torque_constant_Nm_per_A: float

    @property
    def pull_per_rad(self) -> float:
        """Cable pull per motor radian, ρ/G in m/rad.

        G is the reduction ratio (motor turns per drum turn), so θ_motor = G·s/ρ.
        This is the choice consistent with PHYSICS.md §3's T = η·G·τ/ρ by virtual
        work; PHYSICS.md §2 prints θ = s/(G·ρ), which agrees only for G = 1.
        """
        return self.drum_radius / self.gear_ratio

    def tension_from_torque(self, torque_Nm: FloatArray) -> FloatArray:
        """Cable tension T = η·G·τ/ρ from motor output torque, any shape."""
        return self.efficiency * self.gear_ratio * np.asarray(torque_Nm) / self.drum_radius

    def torque_from_tension(self, tension_N: FloatArray) -> FloatArray:
        """Motor torque τ = T·ρ/(η·G), any shape (inverse of tension_from_torque)."""
        return np.asarray(tension_N) * self.drum_radius / (self.efficiency * self.gear_ratio)


@dataclass(frozen=True)
class Drive:
    """Every cable motor's drive, motor side (SI): J·θ̈ + b·θ̇ + τ_c·sgn(θ̇) + τ_load = τ_m.

    rotor_inertia_kg_m2: J, the rotor (and drum, reflected) inertia; viscous_Nm_s_per_rad:
    b; coulomb_Nm: τ_c, the dry friction of the motor and gear; relative_std: the 1σ
    relative uncertainty of J, b and τ_c (a datasheet figure; a calibration replaces it).
    """

    rotor_inertia_kg_m2: float = 2e-6
    viscous_Nm_s_per_rad: float = 1e-4
    coulomb_Nm: float = 5e-4
    relative_std: float = 0.2

    def __post_init__(self) -> None:
        for name in ("rotor_inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "relative_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class Gravity:
    vector_m_s2: tuple[float, float, float]
    linear_density_kg_m: float


@dataclass(frozen=True)
class Robot:
    name: str
    units: tuple[Unit, ...]
    cables: Cables
    actuation: Actuation
    gravity: Gravity | None = None
    source: str = field(default="<built-in>", compare=False)
    drive: Drive = field(default_factory=Drive)

    @property
    def n_units(self) -> int:
        return len(self.units)

    @property
    def lengths(self) -> FloatArray:
        """L_i, shape (N,)."""
        return np.array([u.length for u in self.units])

    @property
    def hole_radii(self) -> FloatArray:
        """r_i, shape (N,)."""
        return np.array([u.hole_radius for u in self.units])

    @property
    def hole_angles(self) -> FloatArray:
        """φ_ij, shape (N, 3)."""
        return np.stack([u.hole_angles for u in self.units])

    @property
    def bending_stiffness(self) -> FloatArray:
        """K_i = E_i·I_i, shape (N,)."""
        return np.array([u.bending_stiffness for u in self.units])

    @property
    def beta_max(self) -> FloatArray:
        """Joint limits β_max,i, shape (N,)."""
        return np.array([u.beta_max for u in self.units])

    @property
    def total_length(self) -> float:
        return float(self.lengths.sum())

    def arc_start(self, unit: int) -> float:
        """Arc length of the base of ``unit`` (0-based index) from the robot base."""
        return float(self.lengths[:unit].sum())
