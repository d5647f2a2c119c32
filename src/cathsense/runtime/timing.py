"""The loop's clock and its statistics: the fixed slot grid, histograms, CPU pinning.

Ticks are scheduled on a fixed grid t0 + k·Δt (sleep, then a short spin); a tick that
starts more than ``late_threshold_s`` after its slot is late; whole missed slots are
skipped, not queued. Period error, lateness, compute time and the latency from the torque
sample to the glove command go into histograms (1 µs bins).

Without real time the loop runs on a virtual clock: :class:`VirtualClock` is advanced by
Δt per tick and nothing sleeps, so headless runs and tests go faster than real time and
their timing figures describe compute only.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class Hist:
    """Cumulative histogram with 1 µs bins up to ``max_s`` (last bin: overflow)."""

    def __init__(self, max_s: float = 0.05) -> None:
        self.counts = np.zeros(int(max_s * 1e6) + 1, dtype=np.int64)
        self.n = 0
        self.max = 0.0

    def add(self, x_s: float) -> None:
        k = int(x_s * 1e6)
        self.counts[min(max(k, 0), len(self.counts) - 1)] += 1
        self.n += 1
        if x_s > self.max:
            self.max = x_s

    def quantile(self, p: float) -> float:
        if self.n == 0:
            return 0.0
        c = np.cumsum(self.counts)
        return (int(np.searchsorted(c, p * self.n)) + 0.5) * 1e-6

    def fraction_below(self, x_s: float) -> float:
        if self.n == 0:
            return 1.0
        k = min(int(x_s * 1e6), len(self.counts))
        return float(self.counts[:k].sum()) / self.n

    def summary(self) -> dict[str, float]:
        return {
            "median_ms": self.quantile(0.5) * 1e3,
            "p99_ms": self.quantile(0.99) * 1e3,
            "max_ms": self.max * 1e3,
        }


@dataclass
class LoopStats:
    """Timing of the loop so far (histograms of the whole run)."""

    ticks: int = 0
    late: int = 0
    skipped: int = 0
    period_error: Hist = field(default_factory=Hist)
    lateness: Hist = field(default_factory=Hist)
    compute: Hist = field(default_factory=Hist)
    latency: Hist = field(default_factory=Hist)

    def summary(self, period_s: float, late_threshold_s: float) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "rate_Hz": 1.0 / period_s,
            "late_ticks": self.late,
            "late_fraction": self.late / self.ticks if self.ticks else 0.0,
            "skipped_slots": self.skipped,
            "within_1ms_fraction": self.lateness.fraction_below(1e-3),
            "period_error_ms": self.period_error.summary(),
            "lateness_ms": self.lateness.summary(),
            "compute_ms": self.compute.summary(),
            "torque_to_glove_latency_ms": self.latency.summary(),
            "late_threshold_ms": late_threshold_s * 1e3,
        }


class VirtualClock:
    """Loop time that only moves when the loop sets it (no sleeping)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def wait_until(slot: float, spin_s: float) -> None:
    """Sleep until ``spin_s`` before ``slot`` (monotonic), then yield until it."""
    while True:
        left = slot - time.monotonic()
        if left <= 0:
            return
        if left > spin_s:
            time.sleep(left - spin_s)
        else:  # the last stretch: yield the GIL but do not sleep (sleep overshoots ~60 µs)
            time.sleep(0)


@contextlib.contextmanager
def realtime_thread(pin_cpu0: bool, rt_priority: int = 0) -> Iterator[dict[str, int]]:
    """For the loop thread in real time: other Python threads (view, watchdog) must hand
    the GIL over within a tick; its sleeps end on time (timer slack 1 µs, not Linux's
    50 µs: a 0.5 ms sleep then overshoots ~20 µs, not ~70 µs, so the spin before a slot
    can be short); optionally keep this thread on CPU 0, where the workers never run
    (they keep off it: cathsense.util.worker); with ``rt_priority`` (1–99) run it under
    SCHED_FIFO at that priority where the system permits (Linux: root, CAP_SYS_NICE or an
    rtprio limit), so that other jobs' CPU-bound work waits for its ticks, not the
    reverse. Yields {"rt_priority": the priority in effect, 0 for the normal scheduler}."""
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(min(old_switch, 1e-4))
    old_slack = set_timer_slack_ns(1000)
    old_cpus = pin_to_cpu0() if pin_cpu0 else None
    old_sched = set_fifo(rt_priority) if rt_priority > 0 else None
    try:
        yield {"rt_priority": rt_priority if old_sched is not None else 0}
    finally:
        if old_sched is not None:
            restore_scheduler(old_sched)
        sys.setswitchinterval(old_switch)
        if old_slack is not None:
            set_timer_slack_ns(old_slack)
        unpin(old_cpus)


def set_fifo(priority: int) -> tuple[int, int] | None:
    """Run the calling thread (Linux: only it) under SCHED_FIFO at ``priority``; returns
    the previous (policy, priority), or None where not permitted or not available."""
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return old
    except (AttributeError, OSError):
        return None


def restore_scheduler(old: tuple[int, int]) -> None:
    """Undo :func:`set_fifo`."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, old[0], os.sched_param(old[1]))


_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


def set_timer_slack_ns(slack_ns: int) -> int | None:
    """Set the calling thread's timer slack (Linux; how late the kernel may end its
    sleeps, to batch wake-ups); returns the previous one, or None where not possible."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        old = int(libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0))
        if old < 0 or libc.prctl(_PR_SET_TIMERSLACK, max(int(slack_ns), 1), 0, 0, 0) != 0:
            return None
        return old
    except (AttributeError, OSError):
        return None


def pin_to_cpu0() -> set[int] | None:
    """Keep the calling thread (Linux: only it) on CPU 0; returns the previous set, or
    None where not possible."""
    try:
        old = os.sched_getaffinity(0)
        if len(old) > 1 and 0 in old:
            os.sched_setaffinity(0, {0})
            return old
    except (AttributeError, OSError):
        pass
    return None


def unpin(cpus: set[int] | None) -> None:
    if cpus is not None:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)


__all__ = [
    "Hist",
    "LoopStats",
    "VirtualClock",
    "pin_to_cpu0",
    "realtime_thread",
    "set_timer_slack_ns",
    "unpin",
    "wait_until",
]
