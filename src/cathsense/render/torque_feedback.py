"""Torque feedback for the article's comparison condition (PHYSICS.md §5).

The master device renders −k·N_c on the operator's hand: the estimated contact
torque, scaled and reversed, as a wrench command. Pure code; the master-device
backends (devices/master) take a :class:`WrenchCommand`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class WrenchCommand:
    """A wrench for the master: force_N (3,) and torque_Nm (3,) in the master's frame {m}.

    Always finite (construction refuses anything else).
    """

    force_N: FloatArray
    torque_Nm: FloatArray

    def __post_init__(self) -> None:
        for name in ("force_N", "torque_Nm"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            if arr.shape != (3,):
                raise ValueError(f"{name}: must have shape (3,) (got {arr.shape})")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


ZERO_WRENCH = WrenchCommand(np.zeros(3), np.zeros(3))


def torque_feedback(
    torque_base_Nm: Sequence[float] | FloatArray,
    gain: float,
    max_torque_Nm: float,
    R_m_0: FloatArray | None = None,
) -> WrenchCommand:
    """−k·N rendered on the master: torque_Nm = −gain · R_m_0 · N, clipped in norm.

    torque_base_Nm: (3,) estimated contact torque in {0}; gain: k (dimensionless,
    N·m on the hand per N·m at the catheter, ≥ 0); max_torque_Nm: the master's limit
    (> 0), the norm is scaled down to it keeping the direction; R_m_0: (3, 3) rotation
    {0} → master frame (identity if None). A non-finite torque gives a zero wrench.
    """
    if not (math.isfinite(gain) and gain >= 0):
        raise ValueError(f"gain: must be finite and >= 0 (got {gain})")
    if not (math.isfinite(max_torque_Nm) and max_torque_Nm > 0):
        raise ValueError(f"max_torque_Nm: must be finite and > 0 (got {max_torque_Nm})")
    n = np.asarray(torque_base_Nm, dtype=np.float64)
    if n.shape != (3,):
        raise ValueError(f"torque_base_Nm: must have shape (3,) (got {n.shape})")
    if R_m_0 is not None:
        R = np.asarray(R_m_0, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError("R_m_0: must be a finite (3, 3) rotation")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
            raise ValueError("R_m_0: must be a proper rotation (R^T R = I, det = +1)")
        n = R @ n
    if not np.all(np.isfinite(n)):
        return ZERO_WRENCH
    tau = -gain * n
    norm = float(np.linalg.norm(tau))
    if norm > max_torque_Nm:
        tau = tau * (max_torque_Nm / norm)
    return WrenchCommand(np.zeros(3), tau)
