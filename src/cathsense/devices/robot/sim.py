"""The ``sim`` robot backend: position-controlled motors over a plant.

Every cable motor is a rotor (inertia J, viscous damping b, Coulomb friction τ_c) under a
PD position loop, loaded by its cable::

    J·θ̈ = τ_m − b·θ̇ − τ_c·sgn(θ̇) − τ_load,   τ_m = clip(k_p·(θ_ref − θ) − k_d·θ̇, ±τ_max),

θ_ref follows the commanded set-points as a cyclic-synchronous drive does: linearly
interpolated over the interval between two commands (at most ``max_speed_rad_s``), so a
1 kHz stream of set-points gives a smooth motion, not a staircase of 1 ms steps;
    τ_load = Actuation.torque_from_tension(T),   (T, q) = plant.tensions(θ)

integrated exactly (θ_ref a ramp, τ_load and the Coulomb torque held over each step
``dt_s``, matrix exponentials precomputed), so any step is stable. A step in which a motor
saturates, reverses or comes to rest is split in 16 pieces, each exact for its own regime;
a motor at rest sticks while |τ_m − τ_load| ≤ τ_c. The torque read-out is the mean of τ_m
since the previous read, at most over ``torque_average_s`` (a drive averages its current
over the sync period; the integral is exact too), the position the one at the read, plus
seeded Gaussian noise, quantised to ``torque_quantum_Nm`` (a drive reporting ‰ of rated
torque); at rest it equals the cable load up to the Coulomb band, so
``tension_from_torque(read().torque_Nm)`` gives back the plant's tensions up to noise,
friction and the PD's steady-state error. In motion it also carries J·θ̈ + b·θ̇ +
τ_c·sgn(θ̇): :mod:`cathsense.estimation.drive` takes them out.

The motor parameters default to the robot description's ``drive`` (J, b, τ_c), so the
plant and the estimator's drive model agree unless a test gives a different MotorModel.

Time: with ``clock`` (default ``time.monotonic``) the model advances to the clock on
every ``read()``/``command()``; with ``clock=None`` it advances only through
:meth:`SimRobot.advance` (headless runs faster than real time, deterministic tests).
The plant is evaluated every ``plant_period_s`` (a multiple of ``dt_s``) and carried on
between **in the motor angles**, not in time: T(θ) ≈ T_a + K·(θ − θ_a), with θ_a the angles
the answer T_a belongs to (a plant in a worker answers older angles: it says which through
``answer_motor_rad``) and K = ∂T/∂θ (3N, 3N), from the plant's ``stiffness(θ)`` where it
has one (else by finite differences of a synchronous plant) and kept current by Broyden's
update from consecutive answers. A slow plant's answer then neither lags the motors while
they move nor runs on after they stop (a hold in time does one or the other: the
read-out's tension would disagree with the angles for a plant period at every start and
stop, which the estimator reads as a contact).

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

from cathsense.devices.robot._sim_kernel import motor_step
from cathsense.devices.robot.base import (
    FloatArray,
    MotorState,
    RobotBackend,
    check_motor_array,
)
from cathsense.devices.robot.plant import Plant, fd_stiffness, make_plant
from cathsense.kinematics import motor_angles
from cathsense.robot import DEFAULT_ROBOT, Drive, Robot, load_robot


@dataclass(frozen=True)
class MotorModel:
    """One cable motor and its position loop (motor side, SI units).

    The defaults give a critically damped loop (k_d + b = 2·√(k_p·J)) at
    ω_n = √(k_p/J) ≈ 7 krad/s with a steady-state error of τ_load/k_p (1 mrad at 0.1 N·m,
    i.e. 20 N on a 5 mm drum). coulomb_Nm: dry friction τ_c (0 here; SimRobot without a
    MotorModel takes J, b and τ_c from the robot's ``drive``, :meth:`from_drive`).


    """

    inertia_kg_m2: float = 2e-6
    damping_Nm_s: float = 1e-4
    kp_Nm_per_rad: float = 100.0
    kd_Nm_s_per_rad: float = 0.028184
    torque_limit_Nm: float = 0.5
    max_speed_rad_s: float = 10.0
    torque_noise_Nm: float = 2e-4
    torque_quantum_Nm: float = 1e-3
    coulomb_Nm: float = 0.0
    interpolate_s: float = 0.01
    torque_average_s: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("inertia_kg_m2", "kp_Nm_per_rad", "torque_limit_Nm", "max_speed_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v!r}")
        for name in (
            "damping_Nm_s",
            "kd_Nm_s_per_rad",
            "torque_noise_Nm",
            "torque_quantum_Nm",
            "coulomb_Nm",
            "interpolate_s",
            "torque_average_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be ≥ 0, got {v!r}")
        if self.coulomb_Nm >= self.torque_limit_Nm:
            raise ValueError(
                f"coulomb_Nm: must be below torque_limit_Nm = {self.torque_limit_Nm}, "
                f"got {self.coulomb_Nm!r}"
            )

    @classmethod
    def from_drive(cls, drive: Drive, **overrides: Any) -> MotorModel:
        """The default motor with the description's J, b and τ_c (``overrides`` on top)."""
        values: dict[str, Any] = {
            "inertia_kg_m2": drive.rotor_inertia_kg_m2,
            "damping_Nm_s": drive.viscous_Nm_s_per_rad,
            "coulomb_Nm": drive.coulomb_Nm,
        }
        values.update(overrides)
        return cls(**values)


def _zoh(A: FloatArray, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The exact step of ẋ = A·x + [0, u₀ + u₁·t]ᵀ over dt (a constant and a ramp input).

    Returns Φ = e^(A·dt) (2, 2), the responses Γ₀, Γ₁ (2,) to u₀ and u₁, and the rows
    (2, 4) that give ∫₀^dt (θ, ω) dt from (θ₀, ω₀, u₀, u₁).
    """
    aug = np.zeros((6, 6))  # (θ, ω, w, y, ∫θ, ∫ω) with w = u₀ + y·t, ẏ = 0
    aug[:2, :2] = A
    aug[1, 2] = 1.0
    aug[2, 3] = 1.0
    aug[4, 0] = aug[5, 1] = 1.0
    E = expm(aug * dt)
    return E[:2, :2], E[:2, 2], E[:2, 3], E[4:6, :4]


# Below this angle change between two answers the secant is the plant's rounding, not its
# stiffness (a warm solve's tolerance over a tiny step), and is not learned.
_SECANT_MIN_RAD = 1e-5
# How far from an answer's angles it is carried on linearly (≈ 20 ms at 3× the default
# joint speed limit): far enough for a plant period, not for a stalled worker.
_CARRY_MAX_RAD = 1e-2


class SimRobot(RobotBackend):
    """Simulated motors over a plant (see the module docstring).

    robot: a Robot or a robot name (default the built-in default robot).
    plant: a Plant instance, or a registered plant name (``plant_options`` go to it).
    motor: the motors' model; default MotorModel.from_drive(robot.drive).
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
        self.motor = motor or MotorModel.from_drive(self.robot.drive)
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
        self._Phi, self._Gam, self._Gam1, self._Int = _zoh(A_lin, self.dt_s)
        # the fast step's coefficients (the compiled kernel: the step runs every 0.5 ms)
        self._fast = np.array(
            [
                float(x)
                for x in (
                *self._Phi[0], self._Gam[0], self._Gam1[0],
                *self._Phi[1], self._Gam[1], self._Gam1[1],
                *self._Int[0], *self._Int[1],
                )
            ]
        )  # fmt: skip
        # Steps with a regime change (saturation, reversal, rest) are split so the switch
        # is found within dt/16 (_sim_kernel.split_motor: its coefficients' order).
        self._sub = 16
        h = self.dt_s / self._sub
        P_l, G_l, G1_l, I_l = _zoh(A_lin, h)
        P_s, G_s, _, _ = _zoh(A_sat, h)
        self._sub_coef = np.concatenate(
            [P_l.ravel(), G_l, G1_l, I_l.ravel(), [P_s[0, 1], P_s[1, 1]], G_s]
        ).astype(np.float64)
        act = self.robot.actuation
        self._drum_radius = float(act.drum_radius)
        self._torque_den = float(act.efficiency * act.gear_ratio)
        self._work = np.zeros((7, theta0.size))  # the kernel's scratch
        self.split_steps = 0  # steps that took the pieces (a regime change)
        self._rate = np.full_like(theta0, m.max_speed_rad_s)  # θ_ref's interpolation speed
        self._t_cmd = -math.inf
        self._ramp = False  # the set-points come as a stream: θ_ref ramps within a step
        self._theta = theta0.copy()
        self._omega = np.zeros_like(theta0)
        self._ref = theta0.copy()  # commanded set-point
        self._ref_p = theta0.copy()  # profiled reference the PD follows
        self._tau_m = np.zeros_like(theta0)
        self._t = clock() if clock is not None else 0.0
        self._steps = 0
        self._K = self._initial_stiffness()  # ∂T/∂θ (3N, 3N), Broyden-updated
        self._T, self._q = self.plant.tensions(self._theta.copy())
        self._T_a, self._theta_a = np.array(self._T, dtype=float), self._answer_angles()
        self._tau_load = np.array(self.robot.actuation.torque_from_tension(self._T), float)
        self._tau_m = self._tau_load.copy()  # start in equilibrium
        self._tau_int = np.zeros_like(theta0)  # ∫τ_m dt since the last read
        self._int_s = 0.0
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
            # a stream of set-points is interpolated over the interval since the previous
            # command (a CSP drive); a lone one is a step (the profile generator's speed)
            elapsed = self._t - self._t_cmd
            self._ramp = elapsed <= self.motor.interpolate_s
            period = max(elapsed, self.dt_s) if self._ramp else self.dt_s
            self._t_cmd = self._t
            self._ref = motor_rad.copy()
            self._rate = np.minimum(
                np.abs(self._ref - self._ref_p) / period, self.motor.max_speed_rad_s
            )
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
        if self._int_s > 0:  # the mean drive torque since the previous read
            self._tau_m = self._tau_int / self._int_s
            self._tau_int = np.zeros_like(self._tau_int)
            self._int_s = 0.0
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

    @property
    def load_tension_N(self) -> FloatArray:
        """The cable tensions (N, 3) the motors are loaded with now: the plant's last
        answer carried on at its rate (first-order hold) — ground truth for the read-out."""
        return self._carried_tensions()

    # -- the plant's answer carried on in the motor angles (module docstring) -----------
    def _answer_angles(self) -> FloatArray:
        th = getattr(self.plant, "answer_motor_rad", None)
        return np.array(self._theta if th is None else th, dtype=float)

    def _initial_stiffness(self) -> FloatArray:
        """∂T/∂θ (3N, 3N) at the start angles: the plant's own, or finite differences of
        a synchronous plant; zero (learned from the answers) for an asynchronous one."""
        n3 = 3 * self.n_units
        stiffness = getattr(self.plant, "stiffness", None)
        if stiffness is not None:
            K = np.asarray(stiffness(self._theta.copy()), dtype=float)
            if K.shape != (n3, n3) or not np.isfinite(K).all():
                raise ValueError(f"plant.stiffness: expected finite ({n3}, {n3}), got {K.shape}")
            return K
        if hasattr(self.plant, "answer_motor_rad"):
            return np.zeros((n3, n3))
        return fd_stiffness(self.plant, self._theta)

    def _take_answer(self) -> None:
        self._T, self._q = self.plant.tensions(self._theta.copy())
        T = np.array(self._T, dtype=float)
        theta = self._answer_angles()
        d_th = (theta - self._theta_a).ravel()
        nn = float(d_th @ d_th)
        if nn > _SECANT_MIN_RAD**2:  # Broyden: K keeps the newest secant exactly
            d_T = (T - self._T_a).ravel()
            self._K += np.outer(d_T - self._K @ d_th, d_th) / nn
        self._T_a, self._theta_a = T, theta

    def _carried_tensions(self) -> FloatArray:
        # a starved worker's answer may lie far behind: the linearisation is trusted only
        # so far from the angles it was made at (beyond, the answer is held there)
        d_th = np.clip((self._theta - self._theta_a).ravel(), -_CARRY_MAX_RAD, _CARRY_MAX_RAD)
        return np.asarray(self._T_a + (self._K @ d_th).reshape(self._theta.shape))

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
        # the whole step is compiled (_sim_kernel.motor_step): the load T_a + K·(θ − θ_a)
        # and its rate K·θ̇ as torques, θ_ref's profile, the exact step, or the pieces
        if self._steps % self._plant_every == 0:
            self._take_answer()
        m = self.motor
        reset = self._int_s >= m.torque_average_s * (1 - 1e-9)  # a full window: the next
        if reset:
            self._int_s = 0.0
        self._profiling, split = motor_step(
            self._theta, self._omega, self._ref, self._ref_p, self._rate, self._tau_int,
            self._tau_load, self._T_a, self._theta_a, self._K, self._fast, self._sub_coef,
            self._sub, self._drum_radius, self._torque_den, _CARRY_MAX_RAD,
            m.kp_Nm_per_rad, m.kd_Nm_s_per_rad, m.inertia_kg_m2, m.coulomb_Nm,
            m.torque_limit_Nm, self.dt_s, self._profiling, self._ramp, reset, self._work,
        )  # fmt: skip
        self.split_steps += split
        self._int_s += self.dt_s
        self._steps += 1
        self._t += self.dt_s


__all__ = ["MotorModel", "SimRobot"]
