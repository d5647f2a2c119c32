"""Constant-curvature kinematics and the driving-space map (PHYSICS.md §2)."""

from cathsense.kinematics.driving import (
    backbone_compression,
    cable_free_lengths,
    cable_pulls,
    cable_stretch,
    common_mode,
    joints_from_motor_angles,
    joints_from_pulls,
    motor_angles,
    motor_angles_from_pulls,
    pulls_from_motor_angles,
    pulls_from_uv,
    uv_from_pulls,
)
from cathsense.kinematics.forward import (
    arc_points,
    backbone_points,
    forward,
    forward_uv,
    joints_from_rotation,
    q_from_uv,
    tip_pose,
    unit_transform,
    uv_from_q,
)
from cathsense.kinematics.inverse import IKResult, inverse
from cathsense.kinematics.jacobian import jacobian, jacobian_uv

__all__ = [
    "IKResult",
    "arc_points",
    "backbone_compression",
    "backbone_points",
    "cable_free_lengths",
    "cable_pulls",
    "cable_stretch",
    "common_mode",
    "forward",
    "forward_uv",
    "inverse",
    "jacobian",
    "jacobian_uv",
    "joints_from_motor_angles",
    "joints_from_pulls",
    "joints_from_rotation",
    "motor_angles",
    "motor_angles_from_pulls",
    "pulls_from_motor_angles",
    "pulls_from_uv",
    "q_from_uv",
    "tip_pose",
    "unit_transform",
    "uv_from_pulls",
    "uv_from_q",
]
