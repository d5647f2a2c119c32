"""Quasi-static model of the cable-driven units (PHYSICS.md §3–4, article eqs. 5–17)."""

from cathsense.statics.cables import (
    CableFriction,
    NoFriction,
    driving_moments,
    driving_wrench,
    motor_torques_from_tensions,
    tensions_from_moments,
    tensions_from_motor_torques,
)
from cathsense.statics.loads import PointLoad, gravity_loads
from cathsense.statics.quasistatic import (
    LoadForm,
    QuasiStaticModel,
    handed_wrenches,
    joints_from_tensions,
    load_moments,
)

__all__ = [
    "CableFriction",
    "LoadForm",
    "NoFriction",
    "PointLoad",
    "QuasiStaticModel",
    "driving_moments",
    "driving_wrench",
    "gravity_loads",
    "handed_wrenches",
    "joints_from_tensions",
    "load_moments",
    "motor_torques_from_tensions",
    "tensions_from_moments",
    "tensions_from_motor_torques",
]
