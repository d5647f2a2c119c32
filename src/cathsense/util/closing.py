"""Context-manager mixins for objects with ``close()`` (and ``open()``).

    class Recorder(Closeable):          # with Recorder(...) as rec: ... -> rec.close()
        def close(self) -> None: ...

    class MasterDevice(Openable):       # with dev: ... -> dev.open() first, close() after
        def open(self) -> None: ...
        def close(self) -> None: ...

``close`` runs on every exit, also when the block raises; the exception propagates.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Self


class Closeable(ABC):
    """``with obj:`` returns ``obj`` and calls ``obj.close()`` on exit."""

    @abstractmethod
    def close(self) -> None:
        """Release what the object holds (idempotent)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Openable(Closeable):
    """Like :class:`Closeable`, but ``with obj:`` calls ``obj.open()`` on entry."""

    @abstractmethod
    def open(self) -> None:
        """Acquire what the object needs (idempotent)."""

    def __enter__(self) -> Self:
        self.open()
        return self
