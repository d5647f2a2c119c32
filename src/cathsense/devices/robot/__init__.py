"""Robot backends: one interface, named backends (after python-can's ``Bus(interface=...)``).

    from cathsense.devices.robot import open_robot
    with open_robot("sim", robot=robot) as backend:          # simulated, no hardware
        ...
    with open_robot("canopen", robot=robot, config=cfg):      # CiA 402 drives
        ...

Backends:

- ``sim`` (:class:`cathsense.devices.robot.sim.SimRobot`): PD position loops on a motor
  model over a :class:`cathsense.devices.robot.plant.Plant` (cable tensions given the
  held motor angles). :class:`~cathsense.devices.robot.plant.KinematicPlant` is the
  built-in testing plant; plants over the quasi-static model or the Cosserat solver
  implement the same protocol.
- ``canopen`` (:class:`cathsense.devices.robot.canopen_backend.CanopenRobot`): one CiA 402
  drive per cable through python-canopen; needs ``pip install cathsense[canopen]``.
  :mod:`cathsense.devices.robot.drive_sim` is a simulated drive for python-can's
  ``virtual`` bus.

``open_robot`` constructs the backend and opens it; the module of a backend is imported
only when it is opened, so optional dependencies stay optional.
"""

from __future__ import annotations

from typing import Any

from cathsense.devices.registry import Registry
from cathsense.devices.robot.base import (
    MissingExtraError,
    MotorState,
    RobotBackend,
    RobotBackendError,
    check_motor_array,
)

REGISTRY = Registry[RobotBackend]("robot", RobotBackendError)
REGISTRY.register("sim", "cathsense.devices.robot.sim:SimRobot")
REGISTRY.register("canopen", "cathsense.devices.robot.canopen_backend:CanopenRobot", "canopen")
#: Backend name -> "module:ClassName" (the registry's live table).
BACKENDS: dict[str, str] = REGISTRY.targets

#: register_backend(name, "module:ClassName", extra=None): add a RobotBackend subclass.
register_backend = REGISTRY.register
#: backend_class(interface): the backend's class, its module imported now.
backend_class = REGISTRY.load


def open_robot(interface: str = "sim", **kwargs: Any) -> RobotBackend:
    """Construct the backend ``interface`` with ``kwargs`` and open it."""
    backend = REGISTRY.create(interface, **kwargs)
    backend.open()
    return backend


__all__ = [
    "BACKENDS",
    "REGISTRY",
    "MissingExtraError",
    "MotorState",
    "RobotBackend",
    "RobotBackendError",
    "backend_class",
    "check_motor_array",
    "open_robot",
    "register_backend",
]
