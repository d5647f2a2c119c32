"""Vibrotactile glove devices: one interface, named backends (after python-can's Bus).

    from cathsense.devices.glove import open_glove
    with open_glove("serial", port="/dev/ttyUSB0") as glove:
        glove.send(command)

Backends: ``sim`` (in process) and ``serial`` (pyserial, docs/glove-protocol.md).
Modules are imported only when their backend is opened.
"""

from __future__ import annotations

from typing import Any

from cathsense.devices.glove.base import GloveDevice, GloveError
from cathsense.devices.registry import Registry

REGISTRY = Registry[GloveDevice]("glove", GloveError)
REGISTRY.register("sim", "cathsense.devices.glove.sim:SimGlove")
REGISTRY.register("serial", "cathsense.devices.glove.serial_link:SerialGlove", extra="serial")
#: Backend name -> "module:ClassName" (the registry's live table).
BACKENDS: dict[str, str] = REGISTRY.targets

#: register_backend(name, "module:ClassName", extra=None): add a GloveDevice subclass.
register_backend = REGISTRY.register
#: backend_class(interface): the backend's class, its module imported now.
backend_class = REGISTRY.load


def open_glove(interface: str = "sim", **kwargs: Any) -> GloveDevice:
    """Open a glove by backend name; keyword arguments go to the backend (e.g. ``port``)."""
    return REGISTRY.create(interface, **kwargs)


__all__ = [
    "BACKENDS",
    "REGISTRY",
    "GloveDevice",
    "GloveError",
    "backend_class",
    "open_glove",
    "register_backend",
]
