"""The glove's motor layout (PHYSICS.md §5, the article's Fig. 5).

Channel c of the glove is motor ``MOTOR_NAMES[c]``. The torque component M_a
(a ∈ x, y, z, base frame {0}) drives the motor of its sign: channel 2a for
M_a > 0 and 2a + 1 for M_a < 0, so one motor of each ±axis pair is on at a time.
"""

from __future__ import annotations

MOTOR_NAMES: tuple[str, ...] = (
    "palm_centre",  # +x
    "index_fingertip",  # −x
    "little_finger_root",  # +y
    "thumb_root",  # −y
    "middle_finger_root",  # +z
    "thenar_eminence",  # −z
)
N_MOTORS = len(MOTOR_NAMES)
AXES = ("x", "y", "z")


def motor_channel(axis: int, positive: bool) -> int:
    """Channel driven by the sign of torque component ``axis`` (0 = x, 1 = y, 2 = z)."""
    if axis not in (0, 1, 2):
        raise ValueError(f"axis: must be 0, 1 or 2 (got {axis})")
    return 2 * axis + (0 if positive else 1)


def motor_axis(channel: int) -> tuple[int, int]:
    """Inverse of :func:`motor_channel`: (axis, sign ±1) of a channel."""
    if not 0 <= channel < N_MOTORS:
        raise ValueError(f"channel: must lie in 0..{N_MOTORS - 1} (got {channel})")
    return channel // 2, 1 if channel % 2 == 0 else -1
