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

import importlib
from typing import Any

from cathsense.devices.master.base import (
    MasterDevice,
    MasterError,
    MasterInput,
    MissingExtraError,
    check_wrench,
)

BACKENDS: dict[str, str] = {
    "web": "cathsense.devices.master.web:WebMaster",
    "script": "cathsense.devices.master.script:ScriptMaster",
    "gamepad": "cathsense.devices.master.gamepad:GamepadMaster",
    "spacemouse": "cathsense.devices.master.spacemouse:SpaceMouseMaster",
    "touch": "cathsense.devices.master.touch:TouchMaster",
}


def register_backend(name: str, target: str) -> None:
    """Add a backend as "module:ClassName" (a MasterDevice subclass)."""
    if ":" not in target:
        raise ValueError(f"target: expected 'module:ClassName' (got {target!r})")
    BACKENDS[name] = target


def backend_class(interface: str) -> type[MasterDevice]:
    target = BACKENDS.get(interface)
    if target is None:
        raise MasterError(
            f"interface: unknown master backend {interface!r} (known: {', '.join(BACKENDS)})"
        )
    module, attr = target.split(":")
    cls: type[MasterDevice] = getattr(importlib.import_module(module), attr)
    return cls


def open_master(interface: str = "web", **kwargs: Any) -> MasterDevice:
    """Construct the backend ``interface`` with ``kwargs`` and open it."""
    dev = backend_class(interface)(**kwargs)
    dev.open()
    return dev


__all__ = [
    "BACKENDS",
    "MasterDevice",
    "MasterError",
    "MasterInput",
    "MissingExtraError",
    "backend_class",
    "check_wrench",
    "open_master",
    "register_backend",
]
