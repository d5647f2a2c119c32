"""The ``touch`` master (3D Systems Touch through pyOpenHaptics; extra ``touch``, not yet
declared in pyproject). It renders torque feedback (``supports_feedback``).

The stylus position (mm in the device frame) maps to a tip target
``origin_m + scale · R_device · p``; the stylus button 1 held = clutch engaged, button 2 =
e-stop. ``render_wrench`` sends the force (N) through the device's servo callback; the
Touch renders forces only, so a torque is rendered as the force pair at the stylus that
produces it about the gimbal, clipped to ``max_force_N``.
Not exercised on hardware in this repository's tests (only the missing-extra path).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cathsense.devices.master.base import (
    MasterDevice,
    MasterInput,
    check_wrench,
    import_extra,
)


class TouchMaster(MasterDevice):
    interface = "touch"
    supports_feedback = True

    def __init__(
        self,
        origin_m: ArrayLike,
        unit: int,
        scale: float = 0.2,
        lever_m: float = 0.05,
        max_force_N: float = 3.0,
        device_name: str = "Default Device",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._oh: Any = import_extra("pyOpenHaptics", "touch", "touch")
        import pyOpenHaptics.hd as hd
        from pyOpenHaptics.hd_callback import hd_callback
        from pyOpenHaptics.hd_device import HapticDevice

        self._origin = np.asarray(origin_m, dtype=float)
        self._unit = unit
        self._scale = float(scale)
        self._lever = float(lever_m)
        self._max_force = float(max_force_N)
        self._clock = clock
        self._lock = threading.Lock()
        self._pos_mm = np.zeros(3)
        self._buttons = 0
        self._force = np.zeros(3)
        self._estop = False

        @hd_callback
        def servo() -> None:
            t = hd.get_transform()
            b = hd.get_buttons()
            with self._lock:
                self._pos_mm = np.array([t[3][0], t[3][1], t[3][2]], dtype=float)
                self._buttons = int(b)
                f = self._force.copy()
            hd.set_force(list(f))

        self._device = HapticDevice(device_name=device_name, callback=servo)

    def read(self) -> MasterInput:
        with self._lock:
            p = self._pos_mm.copy()
            b = self._buttons
        if b & 2:
            self._estop = True
        tip = self._origin + self._scale * p * 1e-3
        return MasterInput(self._clock(), "task", self._unit, None, tip, bool(b & 1), self._estop)

    def render_wrench(self, force_N: ArrayLike, torque_Nm: ArrayLike) -> bool:
        f, tau = check_wrench(force_N, torque_Nm)
        # A torque τ about the gimbal as a force τ × z / lever at the stylus tip.
        f_tau = np.cross(tau, np.array([0.0, 0.0, 1.0])) / self._lever
        total = f + f_tau
        n = float(np.linalg.norm(total))
        if n > self._max_force:
            total *= self._max_force / n
        with self._lock:
            self._force = total
        return True

    def close(self) -> None:
        with self._lock:
            self._force = np.zeros(3)
        self._device.close()
