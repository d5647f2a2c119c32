"""Master devices: one interface, named backends (after python-can's ``Bus``).

    from cathsense.devices.master import open_master
    with open_master("script", path="run.csv", n_units=3) as master:
        inp = master.read()                  # MasterInput

Backends: ``web`` (state holder the browser view writes into; the default),
``script`` (timed trajectory file), ``gamepad`` (pygame; extra ``gamepad``),
``spacemouse`` (pyspacemouse; extra ``spacemouse``), ``touch`` (pyOpenHaptics, renders
torque feedback; extra ``touch``). A backend's module is imported only when it is opened;
a missing optional package raises :class:`MissingExtraError` naming the extra.
"""

from __future__ import annotations

from typing import Any

from cathsense.devices.master.base import (
    MasterDevice,
    MasterError,
    MasterInput,
    MissingExtraError,
    check_wrench,
)
from cathsense.devices.registry import Registry

REGISTRY = Registry[MasterDevice]("master", MasterError)
REGISTRY.register("web", "cathsense.devices.master.web:WebMaster")
REGISTRY.register("script", "cathsense.devices.master.script:ScriptMaster")
REGISTRY.register("gamepad", "cathsense.devices.master.gamepad:GamepadMaster", "gamepad")
REGISTRY.register(
    "spacemouse", "cathsense.devices.master.spacemouse:SpaceMouseMaster", "spacemouse"
)
REGISTRY.register("touch", "cathsense.devices.master.touch:TouchMaster", "touch")
#: Backend name -> "module:ClassName" (the registry's live table).
BACKENDS: dict[str, str] = REGISTRY.targets

#: register_backend(name, "module:ClassName", extra=None): add a MasterDevice subclass.
register_backend = REGISTRY.register
#: backend_class(interface): the backend's class, its module imported now.
backend_class = REGISTRY.load


def open_master(interface: str = "web", **kwargs: Any) -> MasterDevice:
    """Construct the backend ``interface`` with ``kwargs`` and open it."""
    dev = REGISTRY.create(interface, **kwargs)
    dev.open()
    return dev


__all__ = [
    "BACKENDS",
    "REGISTRY",
    "MasterDevice",
    "MasterError",
    "MasterInput",
    "MissingExtraError",
    "backend_class",
    "check_wrench",
    "open_master",
    "register_backend",
]
