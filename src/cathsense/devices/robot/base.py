"""The robot backend interface every backend implements.

A robot backend owns the N×3 cable motors of a catheter robot (unit i = 1…N from the
base, cable j = 1…3, stored 0-based as ``[i-1, j-1]``). Angles are motor-shaft angles
θ_ij in rad, the quantity :func:`cathsense.kinematics.motor_angles` returns (θ = G·s/ρ);
torques are motor output torques τ_ij in N·m, the quantity
:meth:`cathsense.robot.Actuation.tension_from_torque` takes.

Life cycle::

    with open_robot("sim", robot=robot) as backend:   # open() on enter
        backend.enable()                              # power stage on, holding where it is
        backend.command(theta)                        # (N, 3) set-points, rad
        state = backend.read()                        # MotorState
        backend.hold()                                # stop following set-points, hold
    # close() on exit: hold, then release the hardware

Rules every backend keeps (the base class enforces the first two):

- ``command`` rejects anything but a finite (N, 3) array, so no NaN ever reaches a motor.
- While held (after ``hold()``, a fault, or before ``enable()``) set-points are dropped
  silently and the motors keep their position; ``read().held`` says so. ``enable()``
  clears a fault where the hardware allows it and resumes following set-points.
- A fault (drive fault bit, EMCY, lost heartbeat, stalled feedback) holds the robot
  and is reported in ``read().fault`` until the next successful ``enable()``.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cathsense.devices.registry import MissingExtraError as MissingExtraError
from cathsense.errors import CathsenseError
from cathsense.util.closing import Openable
from cathsense.util.types import FloatArray


class RobotBackendError(CathsenseError, RuntimeError):
    """A robot backend could not be opened or enabled, or was used out of order."""


@dataclass(frozen=True)
class MotorState:
    """One sample of every motor.

    t_s: sample time in s (the backend's clock; monotonic).
    position_rad: (N, 3) motor angles θ_ij.
    torque_Nm: (N, 3) motor output torques τ_ij.
    fault: None, or a one-line description of the first fault since ``enable()``.
    held: True while the backend ignores set-points and holds position.
    """

    t_s: float
    position_rad: FloatArray
    torque_Nm: FloatArray
    fault: str | None = None
    held: bool = False


def check_motor_array(value: ArrayLike, n_units: int, what: str = "motor_rad") -> FloatArray:
    """Return ``value`` as a float (N, 3) array, or raise ValueError naming ``what``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: not an array of numbers") from None
    if arr.shape != (n_units, 3):
        raise ValueError(f"{what}: expected shape ({n_units}, 3), got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise ValueError(f"{what}: non-finite value at unit {i + 1}, cable {j + 1}")
    return arr


class RobotBackend(Openable):
    """Base class: validates set-points and provides the context manager.

    Subclasses implement ``_open``, ``_close``, ``_enable``, ``_command``, ``_hold`` and
    ``read``. ``n_units`` must be set in ``__init__``.
    """

    interface: str = "?"
    n_units: int

    def __init__(self, n_units: int) -> None:
        if n_units < 1:
            raise ValueError(f"n_units: must be ≥ 1, got {n_units}")
        self.n_units = n_units
        self._is_open = False

    # -- public API -------------------------------------------------------------------
    def open(self) -> None:
        """Connect to the hardware (idempotent). Motors stay disabled/held."""
        if not self._is_open:
            self._open()
            self._is_open = True

    def close(self) -> None:
        """Hold, then release the hardware (idempotent)."""
        if self._is_open:
            try:
                self._hold(None)
            finally:
                self._close()
                self._is_open = False

    @property
    def is_open(self) -> bool:
        return self._is_open

    def enable(self) -> None:
        """Power the motors, clear a fault if possible, hold the current position, and
        follow set-points from now on. Raises RobotBackendError if it cannot."""
        self._require_open()
        self._enable()

    def command(self, motor_rad: ArrayLike) -> None:
        """Send motor set-points θ_ij, shape (N, 3) in rad. Dropped while held."""
        self._require_open()
        self._command(check_motor_array(motor_rad, self.n_units))

    def hold(self, reason: str | None = None) -> None:
        """Stop following set-points and hold the current position.

        ``reason`` (e.g. "watchdog", "e-stop") is reported in ``read().fault``; None is
        an orderly hold that is not a fault.
        """
        self._require_open()
        self._hold(reason)

    @abstractmethod
    def read(self) -> MotorState:
        """The latest motor sample (never blocks longer than one bus cycle)."""

    # -- to implement -----------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _enable(self) -> None: ...

    @abstractmethod
    def _command(self, motor_rad: FloatArray) -> None: ...

    @abstractmethod
    def _hold(self, reason: str | None) -> None: ...

    # -- helpers ----------------------------------------------------------------------
    def _require_open(self) -> None:
        if not self._is_open:
            raise RobotBackendError(f"{self.interface} robot backend is not open")


def finite_or_raise(value: float, what: str) -> float:
    """``value`` as float if finite, else ValueError naming ``what``."""
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{what}: must be finite, got {value!r}")
    return v
