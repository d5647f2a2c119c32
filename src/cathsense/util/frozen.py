"""A frozen dataclass filled without its generated ``__init__`` (the loop rate's path).

A frozen dataclass' ``__init__`` writes each field through ``object.__setattr__``; at
1 kHz, for results built every tick, that is a measurable part of the tick.
:func:`fill_frozen` writes the instance's ``__dict__`` at once instead. The caller gives
every field (no defaults, no ``__post_init__`` are run): use it only where the values are
the constructor's own.
"""

from __future__ import annotations

from typing import Any, TypeVar

T = TypeVar("T")


def fill_frozen(cls: type[T], values: dict[str, Any]) -> T:
    """An instance of the (frozen, not slotted) dataclass ``cls`` with ``values`` as its
    fields, every one of them given."""
    obj = object.__new__(cls)
    obj.__dict__.update(values)
    return obj


__all__ = ["fill_frozen"]
