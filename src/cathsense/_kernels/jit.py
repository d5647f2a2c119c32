"""``numba.njit``, typed: mypy sees the compiled function's own signature.

numba ships no type information (``ignore_missing_imports`` in ``pyproject.toml`` makes it
``Any``), so a kernel decorated with numba's ``njit`` is ``Any`` to mypy: its callers go
unchecked. This decorator is numba's ``njit`` with the options the package uses, re-typed
with ``ParamSpec``: the decorated kernel keeps its annotated parameters and return type.
Its annotations are for mypy only; numba still compiles one specialisation per argument
types it is called with. Compilation, caching (``cache=True``: numba keys its cache on the
kernel's own file and line, not on this module) and the compiled code are numba's,
unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ParamSpec, TypeVar, cast

import numba

P = ParamSpec("P")
R = TypeVar("R")


def njit(
    *, cache: bool = False, fastmath: bool = False, nogil: bool = False
) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """``numba.njit(cache=…, fastmath=…, nogil=…)`` (numba's defaults), typed for mypy."""
    compile_ = numba.njit(cache=cache, fastmath=fastmath, nogil=nogil)

    def decorate(fn: Callable[P, R]) -> Callable[P, R]:
        return cast("Callable[P, R]", compile_(fn))

    return decorate


__all__ = ["njit"]
