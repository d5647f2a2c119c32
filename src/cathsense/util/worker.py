"""Worker processes beside the 1 kHz loop: one way to start, lower, talk to and end them.

The plant and the recorder each run in a process of their own, so that their
compiled kernels and serialisers never hold the loop's GIL. They share one policy:

- **start method**: ``fork`` where the platform has it (no re-import of the caller's
  ``__main__``, no import guard needed there), else ``spawn``; a caller that must not
  fork (it has threads holding locks) asks for ``spawn``.
- **pipe protocol**: one duplex :func:`multiprocessing.Pipe`; the worker gets its end as
  the first argument of its target. ``None`` sent by the parent means "stop".
- **parent death**: a worker exits within ~0.3 s of its parent's death, however the parent
  died (SIGKILL included). A forked child inherits every pipe end the parent held, so EOF
  on its own pipe is not a reliable signal; instead the child asks the kernel for SIGTERM
  on its parent's death (``PR_SET_PDEATHSIG``, Linux) and also polls ``os.getppid()``.
  SIGTERM in a worker raises :class:`SystemExit`, so its ``finally`` blocks run (the
  recorder closes its file: no recorded trial is lost).
- **priority**: the worker lowers its priority (``nice``) and keeps off CPU 0, where the
  loop may be pinned; a woken worker must not preempt the loop.

    w = start_worker(serve, (robot,), name="cathsense-plant")
    w.conn.send(x); y = w.conn.recv()
    w.close()
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

_PR_SET_PDEATHSIG = 1
PARENT_POLL_S = 0.2


def start_method(prefer: str = "fork") -> str:
    """``prefer`` if this platform offers it, else ``spawn``."""
    return prefer if prefer in mp.get_all_start_methods() else "spawn"


def lower_priority(nice: int = 5, off_cpu0: bool = True) -> None:
    """Lower this process's priority by ``nice`` and keep it off CPU 0 (best effort)."""
    with contextlib.suppress(AttributeError, OSError):
        if nice:
            os.nice(nice)
    if off_cpu0:
        with contextlib.suppress(AttributeError, OSError):
            cpus = sorted(os.sched_getaffinity(0))
            if len(cpus) > 1 and 0 in cpus:
                os.sched_setaffinity(0, cpus[1:])


def _on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(0)


def exit_with_parent(parent_pid: int, use_pdeathsig: bool = True) -> None:
    """Make this process exit (SIGTERM → SystemExit) when ``parent_pid`` dies."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    if use_pdeathsig and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        raise SystemExit(0)

    def watch() -> None:
        ev = threading.Event()
        while not ev.wait(PARENT_POLL_S):
            if os.getppid() != parent_pid:
                os.kill(os.getpid(), signal.SIGTERM)
                return

    threading.Thread(target=watch, name="cathsense-parent-watch", daemon=True).start()


def _bootstrap(
    target: Callable[..., None],
    conn: Any,
    parent_end: Any,
    parent_pid: int,
    pdeathsig: bool,
    nice: int,
    off_cpu0: bool,
    args: tuple[Any, ...],
) -> None:
    with contextlib.suppress(OSError):
        parent_end.close()  # a forked child holds a copy of the parent's end
    exit_with_parent(parent_pid, pdeathsig)
    lower_priority(nice, off_cpu0)
    # EOF or a broken pipe: the parent went away; nothing is left to answer
    with contextlib.suppress(EOFError, BrokenPipeError, KeyboardInterrupt):
        target(conn, *args)


@dataclass
class Worker:
    """A started worker: ``process`` and the parent's end ``conn`` of its pipe."""

    process: Any
    conn: Any
    name: str

    def alive(self) -> bool:
        return bool(self.process.is_alive())

    def close(self, timeout_s: float = 2.0) -> None:
        """Ask the worker to stop (``None``), then terminate, then kill; idempotent."""
        if self.process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError, ValueError):
                self.conn.send(None)
            self.process.join(timeout=timeout_s)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=timeout_s)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=timeout_s)
        with contextlib.suppress(OSError):
            self.conn.close()


def start_worker(
    target: Callable[..., None],
    args: tuple[Any, ...] = (),
    *,
    name: str,
    method: str = "fork",
    nice: int = 5,
    off_cpu0: bool = True,
) -> Worker:
    """Start ``target(conn, *args)`` in a worker process (see the module docstring).

    method: "fork" (default, where available) or "spawn"; nice, off_cpu0: the worker's
    priority policy. PR_SET_PDEATHSIG fires when the *thread* that started the worker
    ends, so it is asked for only when the main thread starts it; the ``getppid`` poll
    covers the other case.
    """
    ctx = mp.get_context(start_method(method))
    parent_end, child_end = ctx.Pipe()
    pdeathsig = threading.current_thread() is threading.main_thread()
    proc = ctx.Process(  # type: ignore[attr-defined]
        target=_bootstrap,
        args=(target, child_end, parent_end, os.getpid(), pdeathsig, nice, off_cpu0, args),
        name=name,
        daemon=True,
    )
    proc.start()
    child_end.close()
    return Worker(proc, parent_end, name)


__all__ = ["Worker", "exit_with_parent", "lower_priority", "start_method", "start_worker"]
