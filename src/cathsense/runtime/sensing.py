"""From a motor sample to what the estimator reads: cable tensions and joint variables.

T = η·G·τ/ρ (the drive's output torque as cable tension), and q from the motor angles
less the stretch of the unwound cables under T (kinematics.driving): θ, T → (u, v) is
linear, so both maps are precomputed; they equal ``joints_from_motor_angles`` to rounding
(tested). This is the same reading as ``cathsense estimate``'s.
"""

from __future__ import annotations

import numpy as np

from cathsense.devices.robot.base import MotorState
from cathsense.kinematics import (
    cable_stretch,
    pulls_from_motor_angles,
    q_from_uv,
    uv_from_pulls,
)
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


class JointReader:
    """Motor samples → (q (N, 2), tensions (N, 3)) for ``robot``."""

    def __init__(self, robot: Robot) -> None:
        n = robot.n_units
        self._n = n
        basis = np.eye(3 * n).reshape(3 * n, n, 3)
        self._A_theta = (
            uv_from_pulls(robot, pulls_from_motor_angles(robot, basis)).reshape(3 * n, 2 * n).T
        )
        self._A_T = uv_from_pulls(robot, cable_stretch(robot, basis)).reshape(3 * n, 2 * n).T
        self._e = 1.0 / robot.cables.axial_stiffness
        act = robot.actuation
        self.tension_per_torque = act.efficiency * act.gear_ratio / act.drum_radius

    def tensions(self, torque_Nm: FloatArray) -> FloatArray:
        """Cable tensions (N, 3) from motor torques (N, 3)."""
        T: FloatArray = torque_Nm * self.tension_per_torque
        return T

    def joints(self, position_rad: FloatArray, tensions_N: FloatArray) -> FloatArray:
        """Joint variables q (N, 2) from motor angles (N, 3) and the cables' tensions."""
        theta = position_rad * (1.0 + self._e * tensions_N)
        uv = (self._A_theta @ theta.ravel() - self._A_T @ tensions_N.ravel()).reshape(self._n, 2)
        return q_from_uv(uv)

    def read(self, state: MotorState) -> tuple[FloatArray, FloatArray]:
        """(q (N, 2), tensions (N, 3)) of one motor sample."""
        T = self.tensions(state.torque_Nm)
        return self.joints(state.position_rad, T), T


__all__ = ["JointReader"]
