"""The ``web`` master: a thread-safe state holder the browser view writes into.

The viser view (built on top of this) calls the setters from its own threads — sliders,
keyboard, the tip-target gizmo, clutch and e-stop buttons — and the loop calls
``read()``. The view reads back the feedback wrench with :meth:`WebMasterState.feedback`.

    state = WebMasterState(n_units=3)
    master = WebMaster(state)            # the loop's MasterDevice
    state.set_joint_target(2, alpha_rad=0.0, beta_rad=0.5)   # from a slider callback
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from cathsense.devices.master.base import (
    FloatArray,
    MasterDevice,
    MasterInput,
    Mode,
    check_wrench,
)


class WebMasterState:
    """The operator's command as the browser sets it. All methods are thread-safe.

    n_units: for checking the selected unit (0-based).
    Starts in joint mode on the most distal unit, straight, clutch engaged, no e-stop.
    """

    def __init__(self, n_units: int, beta_max_rad: float | None = None) -> None:
        if n_units < 1:
            raise ValueError(f"n_units: must be ≥ 1, got {n_units}")
        self.n_units = n_units
        self.beta_max_rad = beta_max_rad
        self._lock = threading.Lock()
        self._mode: Mode = "joint"
        self._unit = n_units - 1
        self._joint: list[tuple[float, float]] = [(0.0, 0.0)] * n_units
        self._tip: FloatArray | None = None
        self._clutch = True
        self._estop = False
        self._force = np.zeros(3)
        self._torque = np.zeros(3)
        self.version = 0  # bumps on every change (the view may poll it)

    def _check_unit(self, unit: int) -> int:
        if not (isinstance(unit, int | np.integer) and 0 <= unit < self.n_units):
            raise ValueError(f"unit: expected 0…{self.n_units - 1} (0-based), got {unit!r}")
        return int(unit)

    def select_unit(self, unit: int) -> None:
        u = self._check_unit(unit)
        with self._lock:
            self._unit = u
            self.version += 1

    def set_mode(self, mode: str) -> None:
        if mode not in ("joint", "task"):
            raise ValueError(f"mode: expected 'joint' or 'task', got {mode!r}")
        with self._lock:
            if mode == "task" and self._tip is None:
                raise ValueError("mode: set a tip target before switching to task mode")
            self._mode = mode  # type: ignore[assignment]
            self.version += 1

    def set_joint_target(self, unit: int, alpha_rad: float, beta_rad: float) -> None:
        u = self._check_unit(unit)
        a, b = float(alpha_rad), float(beta_rad)
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError(f"joint target: must be finite, got ({alpha_rad}, {beta_rad})")
        if b < 0 or (self.beta_max_rad is not None and b > self.beta_max_rad):
            raise ValueError(f"beta_rad: outside [0, {self.beta_max_rad}], got {b}")
        with self._lock:
            self._joint[u] = (a, b)
            self._unit = u
            self.version += 1

    def set_tip_target(self, tip_m: ArrayLike) -> None:
        p = np.array(tip_m, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"tip_target_m: expected 3 finite values, got {p}")
        with self._lock:
            self._tip = p
            self.version += 1

    def set_clutch(self, engaged: bool) -> None:
        with self._lock:
            self._clutch = bool(engaged)
            self.version += 1

    def press_estop(self) -> None:
        with self._lock:
            self._estop = True
            self.version += 1

    def release_estop(self) -> None:
        with self._lock:
            self._estop = False
            self.version += 1

    def snapshot(self, t_s: float) -> MasterInput:
        with self._lock:
            if self._mode == "joint":
                return MasterInput(
                    t_s,
                    "joint",
                    self._unit,
                    self._joint[self._unit],
                    None,
                    self._clutch,
                    self._estop,
                )
            return MasterInput(
                t_s,
                "task",
                self._unit,
                None,
                None if self._tip is None else self._tip.copy(),
                self._clutch,
                self._estop,
            )

    def set_feedback(self, force_N: ArrayLike, torque_Nm: ArrayLike) -> None:
        f, t = check_wrench(force_N, torque_Nm)
        with self._lock:
            self._force, self._torque = f, t

    def feedback(self) -> tuple[FloatArray, FloatArray]:
        """The last wrench the loop asked to render: (force_N (3,), torque_Nm (3,))."""
        with self._lock:
            return self._force.copy(), self._torque.copy()


class WebMaster(MasterDevice):
    """MasterDevice over a :class:`WebMasterState` (created if not given)."""

    interface = "web"
    supports_feedback = False  # the browser shows the wrench; it cannot push the hand

    def __init__(
        self,
        state: WebMasterState | None = None,
        n_units: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if state is None:
            if n_units is None:
                raise ValueError("n_units: needed when no WebMasterState is given")
            state = WebMasterState(n_units)
        self.state = state
        self._clock = clock

    def read(self) -> MasterInput:
        return self.state.snapshot(self._clock())

    def render_wrench(self, force_N: ArrayLike, torque_Nm: ArrayLike) -> bool:
        self.state.set_feedback(force_N, torque_Nm)
        return False
