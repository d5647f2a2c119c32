"""What the renderer sends the glove, and what it takes: motor commands and unit torques.

A :class:`GloveCommand` is six (frequency Hz, amplitude 0–1) pairs in channel order
(:data:`cathsense.render.layout.MOTOR_NAMES`), always finite, f ≥ 0, 0 ≤ a ≤ 1: it
refuses anything else. :class:`UnitTorque` is the renderer's input for one unit in one
sample (:mod:`cathsense.render.vibrotactile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cathsense.render.layout import MOTOR_NAMES, N_MOTORS
from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class UnitTorque:
    """The renderer's input for one unit in one sample.

    unit: 1-based unit number (1 = base, N = tip, as PHYSICS.md); torque_base_Nm: (3,)
    contact torque in the base frame {0}, N·m; significant: whether the estimator
    judged the unit in contact. Non-finite torques are accepted here and rendered off.
    """

    unit: int
    torque_base_Nm: FloatArray
    significant: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.unit, bool) or not isinstance(self.unit, int | np.integer):
            raise ValueError(f"unit: must be an integer unit number (got {self.unit!r})")
        if self.unit < 1:
            raise ValueError(f"unit: unit numbers start at 1 (got {self.unit})")
        arr = np.asarray(self.torque_base_Nm, dtype=np.float64)
        if arr.shape != (3,):
            raise ValueError(f"torque_base_Nm: must have shape (3,) (got {arr.shape})")
        object.__setattr__(self, "unit", int(self.unit))
        object.__setattr__(self, "torque_base_Nm", arr)


@dataclass(frozen=True)
class MotorCommand:
    name: str
    frequency_Hz: float
    amplitude: float


@dataclass(frozen=True)
class GloveCommand:
    """Six motor commands in channel order (MOTOR_NAMES). Always finite, f ≥ 0, 0 ≤ a ≤ 1."""

    frequency_Hz: tuple[float, ...]
    amplitude: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.frequency_Hz) != N_MOTORS or len(self.amplitude) != N_MOTORS:
            raise ValueError(f"GloveCommand: needs {N_MOTORS} frequencies and amplitudes")
        for ch in range(N_MOTORS):
            f = self.frequency_Hz[ch]
            a = self.amplitude[ch]
            if not (math.isfinite(f) and f >= 0.0):
                raise ValueError(f"frequency_Hz[{ch}] ({MOTOR_NAMES[ch]}): must be finite >= 0")
            if not (math.isfinite(a) and 0.0 <= a <= 1.0):
                raise ValueError(f"amplitude[{ch}] ({MOTOR_NAMES[ch]}): must lie in [0, 1]")

    @property
    def motors(self) -> tuple[MotorCommand, ...]:
        return tuple(
            MotorCommand(n, f, a)
            for n, f, a in zip(MOTOR_NAMES, self.frequency_Hz, self.amplitude, strict=True)
        )

    @property
    def active(self) -> tuple[bool, ...]:
        return tuple(a > 0.0 for a in self.amplitude)

    def to_json(self) -> dict[str, Any]:
        return {
            "motors": [
                {"name": m.name, "frequency_Hz": m.frequency_Hz, "amplitude": m.amplitude}
                for m in self.motors
            ]
        }


ALL_OFF = GloveCommand((0.0,) * N_MOTORS, (0.0,) * N_MOTORS)

__all__ = ["ALL_OFF", "GloveCommand", "MotorCommand", "UnitTorque"]
