"""Rendering of contact estimates for the surgeon: vibrotactile glove and torque feedback (pure)."""

from cathsense.render.actuators import PROFILES, ActuatorProfile, get_profile
from cathsense.render.layout import MOTOR_NAMES, N_MOTORS, motor_axis, motor_channel
from cathsense.render.torque_feedback import WrenchCommand, torque_feedback
from cathsense.render.vibrotactile import (
    ALL_OFF,
    Calibration,
    GloveCommand,
    MotorCalibration,
    MotorCommand,
    RenderSettings,
    RenderState,
    UnitTorque,
    calibration_sequence,
    render_sequence,
    render_torque,
    smoothing_group_delay_s,
    step,
)

__all__ = [
    "ALL_OFF",
    "MOTOR_NAMES",
    "N_MOTORS",
    "PROFILES",
    "ActuatorProfile",
    "Calibration",
    "GloveCommand",
    "MotorCalibration",
    "MotorCommand",
    "RenderSettings",
    "RenderState",
    "UnitTorque",
    "WrenchCommand",
    "calibration_sequence",
    "get_profile",
    "motor_axis",
    "motor_channel",
    "render_sequence",
    "render_torque",
    "smoothing_group_delay_s",
    "step",
    "torque_feedback",
]
