"""The loop's safety: trips that latch, the watchdog thread, and the checks of each tick.

Every trip latches until a reset: the glove goes all-off, the robot holds
(``backend.hold(reason)``), no set-points are sent, the master's feedback is zeroed (the
``safe_outputs`` callback does that, from any thread). Trips: an e-stop from the master
or the API; the watchdog — a separate thread trips when no tick has completed for
``watchdog_s`` (the loop or a device call stalled, or the machine is overloaded); robot
feedback that stops advancing for ``watchdog_s``; a master that raises; a glove link down
for ``watchdog_s``; a robot fault; a measured tension above ``tension_limit_N``; a
non-finite set-point.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cathsense.devices.robot.base import MotorState
from cathsense.util.types import FloatArray

# How a stalled loop is reported: what happened, and what the user can do about it.
WATCHDOG_HINT = (
    "the loop stalled: the machine is overloaded or a device call hung; reduce the load "
    "or raise the limit (cathsense demo --watchdog-ms), then Reset"
)


def positive(name: str, v: float, zero_ok: bool = False) -> None:
    """Raise ValueError naming ``name`` unless v is finite and > 0 (≥ 0 with zero_ok)."""
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise ValueError(f"{name}: must be finite and {'>=' if zero_ok else '>'} 0, got {v!r}")


@dataclass(frozen=True)
class SafetyConfig:
    """watchdog_s: stall time before the safe state; motion_scale: robot motion per master
    motion; max_joint_speed_rad_s: rate limit of the target in (u, v); beta_margin_rad:
    joint limit β ≤ β_max − margin; tension_limit_N: trip above this measured tension."""

    watchdog_s: float = 0.15
    motion_scale: float = 1.0
    max_joint_speed_rad_s: float = 0.5
    beta_margin_rad: float = 0.0
    tension_limit_N: float = 60.0

    def __post_init__(self) -> None:
        positive("watchdog_s", self.watchdog_s)
        positive("motion_scale", self.motion_scale)
        positive("max_joint_speed_rad_s", self.max_joint_speed_rad_s)
        positive("beta_margin_rad", self.beta_margin_rad, zero_ok=True)
        positive("tension_limit_N", self.tension_limit_N)


class SafetyMonitor:
    """Latched trips, e-stop and reset requests, the watchdog, and per-tick checks.

    safe_outputs(fault): puts every output in its safe state (called on each trip, from
    the loop thread or the watchdog thread). realtime: the watchdog and the feedback-stall
    check run only in real time (a virtual clock has no wall-time stalls).
    """

    def __init__(
        self,
        config: SafetyConfig,
        realtime: bool,
        safe_outputs: Callable[[str | None], None],
    ) -> None:
        self.config = config
        self.realtime = realtime
        self._safe_outputs = safe_outputs
        self.fault: str | None = None
        self.trips: list[tuple[float, str]] = []
        self.trip_wall_s = math.nan
        self.estop_request: str | None = None
        self.reset_request = False
        self.last_tick_done = time.monotonic()
        self._robot_t_last: float | None = None
        self._robot_t_changed = 0.0
        # a trip (latch + safe outputs) and a reset (clear + resume) exclude each other: a
        # watchdog-thread trip descheduled between its latch and its hold used to hold the
        # robot again after the loop's reset had cleared the latch and re-enabled it, and
        # the next tick tripped on "robot fault: <the e-stop>" (a loaded machine)
        self._lock = threading.RLock()
        self._wd_thread: threading.Thread | None = None
        self._wd_stop = threading.Event()

    # -- trips ------------------------------------------------------------------------
    def trip(self, t: float, reason: str) -> None:
        """Latch ``reason`` (the first trip wins until a reset) and go safe."""
        self._trip(t, reason, -1.0)

    def _trip(self, t: float, reason: str, wait_s: float) -> None:
        # the watchdog waits for the lock at most ``wait_s``: a loop stalled inside a reset
        # (a device call that hangs) must not keep it from going safe
        got = self._lock.acquire(timeout=wait_s)
        try:
            if self.fault is not None:
                return
            self.fault = reason
            self.trips.append((t, reason))
            self._safe_outputs(reason)
            self.trip_wall_s = time.monotonic()
        finally:
            if got:
                self._lock.release()

    def take_requests(self, t: float, resume: Callable[[float], None] | None = None) -> bool:
        """Act on pending requests at the start of a tick; True when a latched fault was
        cleared. ``resume(t)`` (re-enable the outputs) runs then, before any other thread
        can trip."""
        with self._lock:
            cleared = False
            if self.reset_request:
                self.reset_request = False
                self.estop_request = None
                if self.fault is not None:
                    self.fault = None
                    self._robot_t_changed = t
                    cleared = True
                    if resume is not None:
                        resume(t)
            if self.estop_request is not None and self.fault is None:
                self.trip(t, self.estop_request)
            return cleared

    def _trip_estop(self, wait_s: float) -> None:
        """The watchdog's e-stop of a stalled loop: the request as it is under the lock (a
        reset may just have withdrawn it)."""
        got = self._lock.acquire(timeout=wait_s)
        try:
            reason = self.estop_request
            if reason is not None:
                self._trip(time.monotonic(), reason, wait_s)
        finally:
            if got:
                self._lock.release()

    # -- per-tick checks ----------------------------------------------------------------
    def check_robot(self, state: MotorState, t: float) -> None:
        """A robot fault, or feedback whose time stopped advancing for ``watchdog_s``."""
        if state.fault and self.fault is None:
            self.trip(t, f"robot fault: {state.fault}")
        if self._robot_t_last is None or state.t_s != self._robot_t_last:
            self._robot_t_last = state.t_s
            self._robot_t_changed = t
        elif (
            self.realtime
            and self.fault is None
            and t - self._robot_t_changed > self.config.watchdog_s
        ):
            self.trip(t, f"robot feedback stalled for {(t - self._robot_t_changed) * 1e3:.0f} ms")

    def check_tensions(self, tensions: FloatArray, t: float) -> None:
        """Trip above the tension limit, naming the cable. tensions (N, 3)."""
        limit = self.config.tension_limit_N
        if self.fault is None and tensions.max() > limit:
            i, j = np.unravel_index(int(np.argmax(tensions)), tensions.shape)
            where = f"unit {i + 1} cable {j + 1} at {tensions[i, j]:.1f} N"
            self.trip(t, f"tension limit: {where} > {limit:g} N")

    # -- watchdog -----------------------------------------------------------------------
    def start_watchdog(self) -> None:
        if self._wd_thread is not None or not self.realtime:
            return
        # A full collection walks every object the imports made (numba, scipy, viser):
        # tens of ms, at any tick. Collected once now and frozen, they are never walked
        # again; the loop's own garbage is young and acyclic (freed by reference counting
        # or in cheap young collections). Undone when the loop ends.
        gc.collect()
        gc.freeze()
        self.last_tick_done = time.monotonic()
        self._wd_stop = threading.Event()
        self._wd_thread = threading.Thread(
            target=self._watchdog, name="cathsense-watchdog", daemon=True
        )
        self._wd_thread.start()

    def stop_watchdog(self) -> None:
        if self._wd_thread is not None:
            self._wd_stop.set()
            self._wd_thread.join(timeout=2.0)
            self._wd_thread = None
            gc.unfreeze()

    def _watchdog(self) -> None:
        limit = self.config.watchdog_s
        poll = limit / 10.0
        while not self._wd_stop.wait(poll):
            stalled = time.monotonic() - self.last_tick_done
            if self.fault is None and stalled > limit:
                self._trip(
                    time.monotonic(),
                    f"watchdog: no tick for {stalled * 1e3:.0f} ms (limit {limit * 1e3:.0f} ms): "
                    + WATCHDOG_HINT,
                    poll,
                )
            elif self.estop_request is not None and self.fault is None and stalled > poll:
                self._trip_estop(poll)


__all__ = ["WATCHDOG_HINT", "SafetyConfig", "SafetyMonitor", "positive"]
