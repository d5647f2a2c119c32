"""The ``spacemouse`` master (3Dconnexion SpaceMouse through ``pyspacemouse``; needs the
extra ``spacemouse`` = ``pip install pyspacemouse``, not yet declared in pyproject).

Task-space rate control: the puck's translation (x, y, z, each −1…1) moves the tip target
at ``speed_m_s`` from ``start_tip_m``; button 0 held = clutch engaged, button 1 = e-stop.
Not exercised on hardware in this repository's tests (only the missing-extra path).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cathsense.devices.master.base import MasterDevice, MasterError, MasterInput, import_extra


class SpaceMouseMaster(MasterDevice):
    interface = "spacemouse"

    def __init__(
        self,
        start_tip_m: ArrayLike,
        unit: int,
        speed_m_s: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._sm: Any = import_extra("pyspacemouse", "spacemouse", "spacemouse")
        if not self._sm.open():
            raise MasterError("spacemouse: no device found")
        p = np.array(start_tip_m, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"start_tip_m: expected 3 finite values, got {p}")
        self._tip = p
        self._unit = unit
        self._speed = float(speed_m_s)
        self._clock = clock
        self._t = clock()
        self._estop = False

    def read(self) -> MasterInput:
        s = self._sm.read()
        now = self._clock()
        dt, self._t = now - self._t, now
        buttons = list(getattr(s, "buttons", []) or [])
        clutch = bool(buttons[0]) if buttons else False
        if len(buttons) > 1 and buttons[1]:
            self._estop = True
        rate = np.array([s.x, s.y, s.z], dtype=float)
        if clutch and np.isfinite(rate).all():
            self._tip = self._tip + np.clip(rate, -1, 1) * self._speed * dt
        return MasterInput(now, "task", self._unit, None, self._tip.copy(), clutch, self._estop)

    def close(self) -> None:
        self._sm.close()
