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


TERMINATED = threading.Event()  # set by SIGTERM inside terminate_as_interrupt()


def _flag(signum: int, frame: Any) -> None:
    # only a flag: an exception raised here could land inside a compiled (numba) call,
    # which turns it into a SystemError; the loops poll the flag and raise Terminated
    TERMINATED.set()


def check_terminated() -> None:
    """Raise :class:`Terminated` if SIGTERM arrived (call it where it is safe to stop)."""
    if TERMINATED.is_set():
        raise Terminated()


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within this block SIGTERM sets :data:`TERMINATED`; :func:`check_terminated` raises
    :class:`Terminated` from it, and so does leaving the block."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    TERMINATED.clear()
    old = signal.signal(signal.SIGTERM, _flag)
    try:
        yield
        check_terminated()
    finally:
        signal.signal(signal.SIGTERM, old)


__all__ = ["TERMINATED", "Terminated", "check_terminated", "terminate_as_interrupt"]
