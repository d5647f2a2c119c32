"""The master-device interface every backend implements.

A master device is what the operator holds: it produces one :class:`MasterInput` per
``read()`` and, where it can, renders a wrench back (``render_wrench``, the article's
torque-feedback condition). Conventions:

- ``selected_unit`` is 0-based in code (unit 1 of PHYSICS.md is 0); files and the log
  write it 1-based.
- ``mode == "joint"``: ``joint_target`` = (α, β) in rad for the selected unit, β ≥ 0;
  ``tip_target_m`` is None. ``mode == "task"``: ``tip_target_m`` (3,) in frame {0}, m;
  ``joint_target`` is None.
- ``clutch`` True = engaged: the master's motion drives the robot. False = disengaged:
  the robot holds while the operator repositions (the loop keeps the last target).
- ``estop`` True = emergency stop requested (latched by the loop, not by the device).
- Inputs are finite; backends refuse to produce NaN.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from cathsense.devices.registry import MissingExtraError as MissingExtraError
from cathsense.devices.registry import import_extra as _import_extra
from cathsense.errors import CathsenseError
from cathsense.util.closing import Openable
from cathsense.util.types import FloatArray

Mode = Literal["joint", "task"]


class MasterError(CathsenseError, RuntimeError):
    """A master device could not be opened or failed; the message names the device."""


def import_extra(module: str, extra: str, what: str) -> Any:
    """Import ``module`` or raise MissingExtraError naming ``pip install cathsense[extra]``
    (``what`` names the master, e.g. "gamepad")."""
    return _import_extra(module, extra, f"{what} master")


@dataclass(frozen=True)
class MasterInput:
    """One sample of the operator's command (see the module docstring)."""

    t_s: float
    mode: Mode
    selected_unit: int
    joint_target: tuple[float, float] | None = None
    tip_target_m: FloatArray | None = None
    clutch: bool = True
    estop: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("joint", "task"):
            raise ValueError(f"mode: expected 'joint' or 'task', got {self.mode!r}")
        if self.selected_unit < 0:
            raise ValueError(f"selected_unit: must be ≥ 0 (0-based), got {self.selected_unit}")
        if not math.isfinite(self.t_s):
            raise ValueError(f"t_s: must be finite, got {self.t_s!r}")
        if self.mode == "joint":
            if self.joint_target is None or len(self.joint_target) != 2:
                raise ValueError("joint_target: (alpha, beta) required in joint mode")
            a, b = self.joint_target
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ValueError(f"joint_target: must be finite, got {self.joint_target}")
            if b < 0:
                raise ValueError(f"joint_target: beta must be ≥ 0, got {b}")
        else:
            if self.tip_target_m is None:
                raise ValueError("tip_target_m: (x, y, z) required in task mode")
            p = np.asarray(self.tip_target_m, dtype=float)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise ValueError(f"tip_target_m: expected 3 finite values, got {p}")
            object.__setattr__(self, "tip_target_m", p)


def check_wrench(force_N: ArrayLike, torque_Nm: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Both as finite (3,) arrays, else ValueError naming the argument."""
    out = []
    for name, v in (("force_N", force_N), ("torque_Nm", torque_Nm)):
        a = np.asarray(v, dtype=float)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"{name}: expected 3 finite values, got {a}")
        out.append(a)
    return out[0], out[1]


class MasterDevice(Openable):
    """Base class: ``read()``, optional ``render_wrench``, context manager."""

    interface: str = "?"
    #: True when ``render_wrench`` reaches the operator's hand.
    supports_feedback: bool = False

    def open(self) -> None:
        """Acquire the device (idempotent); most backends open in ``__init__``."""

    @abstractmethod
    def read(self) -> MasterInput:
        """The operator's current command (non-blocking)."""

    def render_wrench(self, force_N: ArrayLike, torque_Nm: ArrayLike) -> bool:
        """Render a wrench on the operator's hand; False if this device cannot.

        Values are checked (finite (3,)) even where nothing is rendered."""
        check_wrench(force_N, torque_Nm)
        return False

    def close(self) -> None:
        """Stop any feedback, release the device (idempotent)."""
