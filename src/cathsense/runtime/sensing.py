"""From a motor sample to what the estimator reads: cable tensions and joint variables.

With the drive model (default) the tensions are read through each motor's dynamics
(:class:`cathsense.estimation.drive.DriveObserver`: inertia, viscous and Coulomb friction
taken out, and a per-cable std that grows with speed and acceleration for the estimator's
χ² test); without it T = η·G·τ/ρ (the drive's output torque as cable tension). q comes
from the motor angles of the same sample
less the stretch of the unwound cables under T (kinematics.driving): θ, T → (u, v) is
linear, so both maps are precomputed; they equal ``joints_from_motor_angles`` to rounding
(tested). This is the same reading as ``cathsense estimate``'s.
"""

from __future__ import annotations

import numpy as np

from cathsense.devices.robot.base import MotorState
from cathsense.estimation.drive import DriveObserver, DriveParams, ObserverConfig
from cathsense.kinematics import (
    cable_stretch,
    pulls_from_motor_angles,
    q_from_uv,
    uv_from_pulls,
)
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


class JointReader:
    """Motor samples → (q (N, 2), tensions (N, 3)) for ``robot``.

    drive: None (torque read as tension), or the drive parameters to read through (a
    DriveParams, or True for the description's ``[drive]``); tension_noise_N: the torque
    reading's own 1σ as tension.
    """

    def __init__(
        self,
        robot: Robot,
        drive: DriveParams | bool | None = None,
        tension_noise_N: float = 0.08,
    ) -> None:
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
        self.observer: DriveObserver | None = None
        if drive is not None and drive is not False:
            params = DriveParams.from_robot(robot) if drive is True else drive
            assert isinstance(params, DriveParams)
            cfg = ObserverConfig(tension_noise_N=tension_noise_N)
            self.observer = DriveObserver(params, robot.actuation, cfg)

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
        """(q (N, 2), tensions (N, 3)) of one motor sample, torque read as tension."""
        T = self.tensions(state.torque_Nm)
        return self.joints(state.position_rad, T), T

    def observe(self, state: MotorState) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """(q (N, 2), tensions (N, 3), their std (N, 3) or None): the sample read through
        the drive model where there is one (q from the same instant's angles and the
        observed tensions), else as :meth:`read`."""
        if self.observer is None:
            q, T = self.read(state)
            return q, T, None
        r = self.observer.update(state.t_s, state.position_rad, state.torque_Nm)
        return self.joints(state.position_rad, r.tension_N), r.tension_N, r.tension_std_N

    def reset(self) -> None:
        """Forget the drive model's history (after a hold the motion restarts)."""
        if self.observer is not None:
            self.observer.reset()


__all__ = ["JointReader"]
