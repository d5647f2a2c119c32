"""Robot descriptions (PHYSICS.md §1)."""

from cathsense.robot.description import Actuation, Cables, Drive, Gravity, Robot, Unit
from cathsense.robot.loader import (
    BUILTIN_NAMES,
    DEFAULT_ROBOT,
    RobotFileError,
    load_robot,
    parse_robot,
    robot_to_dict,
)

__all__ = [
    "BUILTIN_NAMES",
    "DEFAULT_ROBOT",
    "Actuation",
    "Cables",
    "Drive",
    "Gravity",
    "Robot",
    "RobotFileError",
    "Unit",
    "load_robot",
    "parse_robot",
    "robot_to_dict",
]
