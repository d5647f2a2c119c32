"""SIGTERM as Ctrl-C: a terminated command shuts down the way an interrupted one does.

A service manager, ``timeout`` or ``kill`` sends SIGTERM; Python's default for it ends the
process at once, without ``finally`` blocks: the glove would stay on, the robot unheld and
the recording without its summary. :func:`terminate_as_interrupt` turns SIGTERM into
:class:`Terminated` (a ``KeyboardInterrupt``), so the same shutdown path runs.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (exit status 143 by convention)."""

    exit_code = 128 + signal.SIGTERM


def _raise(signum: int, frame: Any) -> None:
    raise Terminated()


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within this block SIGTERM raises :class:`Terminated` in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


__all__ = ["Terminated", "terminate_as_interrupt"]
