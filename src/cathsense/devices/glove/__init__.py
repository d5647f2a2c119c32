"""Vibrotactile glove devices: one interface, named backends (after python-can's Bus).

    from cathsense.devices.glove import open_glove
    with open_glove("serial", port="/dev/ttyUSB0") as glove:
        glove.send(command)

Backends: ``sim`` (in process) and ``serial`` (pyserial, docs/glove-protocol.md).
Modules are imported only when their backend is opened.
"""

from __future__ import annotations

import importlib
from typing import Any

from cathsense.devices.glove.base import GloveDevice, GloveError

BACKENDS: dict[str, str] = {
    "sim": "cathsense.devices.glove.sim:SimGlove",
    "serial": "cathsense.devices.glove.serial_link:SerialGlove",
}


def register_backend(name: str, target: str) -> None:
    """Add a backend as "module:ClassName" (a GloveDevice subclass)."""
    if ":" not in target:
        raise ValueError(f"target: expected 'module:ClassName' (got {target!r})")
    BACKENDS[name] = target


def backend_class(interface: str) -> type[GloveDevice]:
    target = BACKENDS.get(interface)
    if target is None:
        raise GloveError(
            f"interface: unknown glove backend {interface!r} (known: {', '.join(BACKENDS)})"
        )
    module, attr = target.split(":")
    cls: type[GloveDevice] = getattr(importlib.import_module(module), attr)
    return cls


def open_glove(interface: str = "sim", **kwargs: Any) -> GloveDevice:
    """Open a glove by backend name; keyword arguments go to the backend (e.g. ``port``)."""
    return backend_class(interface)(**kwargs)


__all__ = [
    "BACKENDS",
    "GloveDevice",
    "GloveError",
    "backend_class",
    "open_glove",
    "register_backend",
]
