"""Named, lazily imported device backends (after python-can's ``Bus(interface=...)``).

Each device family (glove, master, robot) keeps one :class:`Registry` mapping backend
names to ``"module:ClassName"``; a backend's module is imported only when it is asked for,
so optional dependencies stay optional::

    REGISTRY = Registry[GloveDevice]("glove", GloveError)
    REGISTRY.register("serial", "cathsense.devices.glove.serial_link:SerialGlove")
    glove = REGISTRY.create("serial", port="/dev/ttyUSB0")

An unknown name raises the family's error listing the known names; a backend registered
with ``extra=`` whose module cannot import one of its dependencies raises
:class:`MissingExtraError` naming ``pip install cathsense[EXTRA]``.
"""

from __future__ import annotations

import importlib
from typing import Any, Generic, TypeVar, cast

from cathsense.errors import CathsenseError

T = TypeVar("T")


class MissingExtraError(CathsenseError, ImportError):
    """An optional dependency of a backend is not installed; the message names the extra."""


def import_extra(module: str, extra: str, what: str) -> Any:
    """Import ``module`` or raise MissingExtraError naming ``pip install cathsense[extra]``.

    ``what`` names the device in the message, e.g. "gamepad master"."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(
            f"the {what} needs the '{module}' package: pip install cathsense[{extra}]"
        ) from None


class Registry(Generic[T]):
    """Backend names -> ``"module:ClassName"`` targets of one device family.

    ``kind`` names the family in messages ("glove"); ``error`` is the family's exception,
    raised for an unknown name. ``targets`` is the live name -> target dict (the families
    publish it as ``BACKENDS``).
    """

    def __init__(self, kind: str, error: type[Exception]) -> None:
        self.kind = kind
        self.error = error
        self.targets: dict[str, str] = {}
        self._extras: dict[str, str] = {}

    def register(self, name: str, target: str, extra: str | None = None) -> None:
        """Add (or replace) backend ``name`` as ``"module:ClassName"``; ``extra`` is the
        optional-dependency group its module needs (``pip install cathsense[extra]``)."""
        if ":" not in target:
            raise ValueError(f"target: expected 'module:ClassName' (got {target!r})")
        self.targets[name] = target
        if extra is None:
            self._extras.pop(name, None)
        else:
            self._extras[name] = extra

    def names(self) -> tuple[str, ...]:
        """The registered backend names, in registration order."""
        return tuple(self.targets)

    def load(self, interface: str) -> type[T]:
        """The class of backend ``interface`` (its module imported now)."""
        target = self.targets.get(interface)
        if target is None:
            raise self.error(
                f"interface: unknown {self.kind} backend {interface!r} "
                f"(known: {', '.join(self.targets)})"
            )
        module, attr = target.split(":")
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            extra = self._extras.get(interface)
            missing = exc.name or ""
            # the backend's own module missing is a registration bug, not a missing extra
            if (
                extra is None
                or not missing
                or module == missing
                or module.startswith(missing + ".")
            ):
                raise
            raise MissingExtraError(
                f"the {interface} {self.kind} backend needs the '{missing}' package: "
                f"pip install cathsense[{extra}]"
            ) from None
        return cast("type[T]", getattr(mod, attr))

    def create(self, interface: str, /, **kwargs: Any) -> T:
        """Construct backend ``interface`` with ``kwargs`` (not opened)."""
        return self.load(interface)(**kwargs)
