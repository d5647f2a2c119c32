"""The ``sim`` robot backend: position-controlled motors over a plant.

Every cable motor is a rotor (inertia J, viscous damping b) under a PD position loop,
loaded by its cable::

    J·θ̈ = τ_m − b·θ̇ − τ_load,   τ_m = clip(k_p·(θ_ref − θ) − k_d·θ̇, ±τ_max),

θ_ref follows the commanded set-point at most at ``max_speed_rad_s`` (the drive's
profile generator), so set-point steps do not saturate the loop;
    τ_load = Actuation.torque_from_tension(T),   (T, q) = plant.tensions(θ)

integrated exactly (zero-order hold of θ_ref and τ_load over each step ``dt_s``, matrix
exponential precomputed, saturated steps with their own exact map), so any step is
stable. The torque read-out is τ_m plus seeded Gaussian noise, quantised to
``torque_quantum_Nm`` (a drive reporting ‰ of rated torque); at rest it equals the cable
load, so ``tension_from_torque(read().torque_Nm)`` gives back the plant's tensions up to
noise and the PD's steady-state error.

Time: with ``clock`` (default ``time.monotonic``) the model advances to the clock on
every ``read()``/``command()``; with ``clock=None`` it advances only through
:meth:`SimRobot.advance` (headless runs faster than real time, deterministic tests).
The plant is evaluated every ``plant_period_s`` (a multiple of ``dt_s``) and held between.

    backend = SimRobot(robot, plant="kinematic", start_q=q0, clock=None)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import expm

from cathsense.devices.robot.base import (
    FloatArray,
    MotorState,
    RobotBackend,
    check_motor_array,
)
from cathsense.devices.robot.plant import Plant, make_plant
from cathsense.kinematics import motor_angles
from cathsense.robot import DEFAULT_ROBOT, Robot, load_robot


@dataclass(frozen=True)
class MotorModel:
    """One cable motor and its position loop (motor side, SI units).

    The defaults give a critically damped loop (k_d + b = 2·√(k_p·J)) at
    ω_n = √(k_p/J) ≈ 7 krad/s with a steady-state error of τ_load/k_p (1 mrad at 0.1 N·m,
    i.e. 20 N on a 5 mm drum).
    """

    inertia_kg_m2: float = 2e-6
    damping_Nm_s: float = 1e-4
    kp_Nm_per_rad: float = 100.0
    kd_Nm_s_per_rad: float = 0.028184
    torque_limit_Nm: float = 0.5
    max_speed_rad_s: float = 10.0
    torque_noise_Nm: float = 2e-4
    torque_quantum_Nm: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("inertia_kg_m2", "kp_Nm_per_rad", "torque_limit_Nm", "max_speed_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        for name in ("damping_Nm_s", "kd_Nm_s_per_rad", "torque_noise_Nm", "torque_quantum_Nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be ≥ 0, got {v!r}")


def _zoh(A: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Φ = e^(A·dt) and Γ = ∫₀^dt e^(A·s) ds·[0, 1]ᵀ for ẋ = A·x + [0, u]ᵀ."""
    aug = np.zeros((3, 3))
    aug[:2, :2] = A
    aug[1, 2] = 1.0
    E = expm(aug * dt)
    return E[:2, :2], E[:2, 2]


class SimRobot(RobotBackend):
    """Simulated motors over a plant (see the module docstring).

    robot: a Robot or a robot name (default the built-in default robot).
    plant: a Plant instance, or a registered plant name (``plant_options`` go to it).
    start_q: (N, 2) initial joint variables; or start_motor_rad (N, 3); default straight.
    dt_s: motor integration step; plant_period_s: plant evaluation period (≥ dt_s).
    seed: seeds the torque noise.
    """

    interface = "sim"

    def __init__(
        self,
        robot: Robot | str = DEFAULT_ROBOT,
        plant: Plant | str = "kinematic",
        *,
        plant_options: dict[str, Any] | None = None,
        motor: MotorModel | None = None,
        start_q: ArrayLike | None = None,
        start_motor_rad: ArrayLike | None = None,
        dt_s: float = 1e-3,
        plant_period_s: float | None = None,
        seed: int | None = 0,
        clock: Callable[[], float] | None = time.monotonic,
    ) -> None:
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        super().__init__(self.robot.n_units)
        self.plant: Plant = (
            make_plant(plant, self.robot, **(plant_options or {}))
            if isinstance(plant, str)
            else plant
        )
        if self.plant.robot.n_units != self.n_units:
            raise ValueError(
                f"plant: built for {self.plant.robot.n_units} units, robot has {self.n_units}"
            )
        self.motor = motor or MotorModel()
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s: must be > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        period = self.dt_s if plant_period_s is None else float(plant_period_s)
        if not (math.isfinite(period) and period >= self.dt_s * (1 - 1e-9)):
            raise ValueError(f"plant_period_s: must be ≥ dt_s = {self.dt_s}, got {period!r}")
        self._plant_every = max(1, round(period / self.dt_s))
        if start_q is not None and start_motor_rad is not None:
            raise ValueError("start_q, start_motor_rad: give one or neither")
        if start_q is not None:
            q0 = np.asarray(start_q, dtype=float)
            if q0.shape != (self.n_units, 2) or not np.isfinite(q0).all():
                raise ValueError(f"start_q: expected finite (N, 2) = ({self.n_units}, 2)")
            theta0 = motor_angles(self.robot, q0)
        elif start_motor_rad is not None:
            theta0 = check_motor_array(start_motor_rad, self.n_units, "start_motor_rad")
        else:
            theta0 = np.zeros((self.n_units, 3))
        self._clock = clock
        self._rng = np.random.default_rng(seed)
        m = self.motor
        J = m.inertia_kg_m2
        A_lin = np.array(
            [[0.0, 1.0], [-m.kp_Nm_per_rad / J, -(m.kd_Nm_s_per_rad + m.damping_Nm_s) / J]]
        )
        A_sat = np.array([[0.0, 1.0], [0.0, -m.damping_Nm_s / J]])
        self._Phi, self._Gam = _zoh(A_lin, self.dt_s)
        # Saturated steps are split so the switch back to linear is found within dt/16.
        self._sub = 16
        self._Phi_l16, self._Gam_l16 = _zoh(A_lin, self.dt_s / self._sub)
        self._Phi_s, self._Gam_s = _zoh(A_sat, self.dt_s / self._sub)
        self._theta = theta0.copy()
        self._omega = np.zeros_like(theta0)
        self._ref = theta0.copy()  # commanded set-point
        self._ref_p = theta0.copy()  # profiled reference the PD follows
        self._tau_m = np.zeros_like(theta0)
        self._t = clock() if clock is not None else 0.0
        self._steps = 0
        self._T, self._q = self.plant.tensions(self._theta.copy())
        self._tau_load = np.asarray(self.robot.actuation.torque_from_tension(self._T))
        self._tau_m = self._tau_load.copy()  # start in equilibrium
        self._held = True
        self._fault: str | None = None
        self._profiling = False  # θ_ref still on its way to the set-point

    # -- RobotBackend ----------------------------------------------------------------
    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _enable(self) -> None:
        self._sync_clock()
        self._ref = self._theta.copy()
        self._ref_p = self._theta.copy()
        self._fault = None
        self._held = False
        self._profiling = False

    def _command(self, motor_rad: FloatArray) -> None:
        self._sync_clock()
        if not self._held:
            self._ref = motor_rad.copy()
            self._profiling = True

    def _hold(self, reason: str | None) -> None:
        self._sync_clock()
        if reason is not None and self._fault is None:
            self._fault = reason
        if not self._held:
            self._ref = self._theta.copy()
            self._ref_p = self._theta.copy()
            self._profiling = False
        self._held = True

    def read(self) -> MotorState:
        self._require_open()
        self._sync_clock()
        m = self.motor
        tau = self._tau_m
        if m.torque_noise_Nm > 0:
            tau = tau + self._rng.normal(0.0, m.torque_noise_Nm, tau.shape)
        if m.torque_quantum_Nm > 0:
            tau = np.round(tau / m.torque_quantum_Nm) * m.torque_quantum_Nm
        return MotorState(
            t_s=self._t,
            position_rad=self._theta.copy(),
            torque_Nm=tau,
            fault=self._fault,
            held=self._held,
        )

    # -- simulation ------------------------------------------------------------------
    def inject_fault(self, message: str = "simulated drive fault") -> None:
        """Fault as a drive would: hold and report ``message``."""
        self._hold(message)

    @property
    def t_s(self) -> float:
        """Model time in s."""
        return self._t

    @property
    def plant_state(self) -> tuple[FloatArray, FloatArray]:
        """The plant's last answer: (tensions_N (N, 3), q (N, 2)) — ground truth."""
        return self._T.copy(), self._q.copy()

    def advance(self, duration_s: float) -> None:
        """Advance the model by ``duration_s`` (whole steps; the remainder carries over)."""
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration_s: must be ≥ 0, got {duration_s!r}")
        self._advance_to(self._t + duration_s)

    def _sync_clock(self) -> None:
        if self._clock is not None:
            self._advance_to(self._clock())

    def _advance_to(self, t_s: float) -> None:
        n = math.floor((t_s - self._t) / self.dt_s + 1e-9)
        for _ in range(max(0, n)):  # whole steps; model time trails t_s by < dt_s
            self._step()

    def _step(self) -> None:
        m = self.motor
        if self._steps % self._plant_every == 0:
            self._T, self._q = self.plant.tensions(self._theta.copy())
            self._tau_load = np.asarray(self.robot.actuation.torque_from_tension(self._T))
        J = m.inertia_kg_m2
        if self._profiling:  # once θ_ref has arrived it stays (until the next command)
            step = m.max_speed_rad_s * self.dt_s
            d = self._ref - self._ref_p
            if np.abs(d).max() <= step:
                self._ref_p = self._ref.copy()
                self._profiling = False
            else:
                self._ref_p = self._ref_p + np.clip(d, -step, step)
        ref = self._ref_p
        tau_pd = m.kp_Nm_per_rad * (ref - self._theta) - m.kd_Nm_s_per_rad * self._omega
        if np.abs(tau_pd).max() <= m.torque_limit_Nm:
            u = (m.kp_Nm_per_rad * ref - self._tau_load) / J
            P, G = self._Phi, self._Gam
            th = P[0, 0] * self._theta + P[0, 1] * self._omega + G[0] * u
            om = P[1, 0] * self._theta + P[1, 1] * self._omega + G[1] * u
            self._tau_m = tau_pd
        else:
            th, om, self._tau_m = self._saturated_step(ref)
        self._theta, self._omega = th, om
        self._steps += 1
        self._t += self.dt_s

    def _saturated_step(self, ref: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """One step in dt/16 pieces, each exact for its own (linear or saturated) regime."""
        m = self.motor
        J = m.inertia_kg_m2
        th, om = self._theta, self._omega
        tau_sum = np.zeros_like(th)
        Pl, Gl, Ps, Gs = self._Phi_l16, self._Gam_l16, self._Phi_s, self._Gam_s
        for _ in range(self._sub):
            tau_pd = m.kp_Nm_per_rad * (ref - th) - m.kd_Nm_s_per_rad * om
            sat = np.abs(tau_pd) > m.torque_limit_Nm
            tau = np.clip(tau_pd, -m.torque_limit_Nm, m.torque_limit_Nm)
            u_l = (m.kp_Nm_per_rad * ref - self._tau_load) / J
            u_s = (tau - self._tau_load) / J
            th_l = Pl[0, 0] * th + Pl[0, 1] * om + Gl[0] * u_l
            om_l = Pl[1, 0] * th + Pl[1, 1] * om + Gl[1] * u_l
            th_s = th + Ps[0, 1] * om + Gs[0] * u_s
            om_s = Ps[1, 1] * om + Gs[1] * u_s
            th, om = np.where(sat, th_s, th_l), np.where(sat, om_s, om_l)
            tau_sum += tau
        return th, om, tau_sum / self._sub


__all__ = ["MotorModel", "SimRobot"]
