"""Cable tension from drive torque through each motor's dynamics (a momentum observer).

A cable motor's torque is not only its cable's load (PHYSICS.md §3, T = η·G·τ/ρ). The
rotor also needs torque to accelerate and to overcome its friction::

    τ_m = J·θ̈ + b·θ̇ + τ_c·sgn(θ̇) + τ_load,      T = η·G·τ_load/ρ

(J rotor inertia, b viscous and τ_c Coulomb friction, motor side; the robot file's
``[drive]``, or a calibration). Read as tension, the drive terms are false ΔM whenever the
robot moves. :class:`DriveObserver` takes them out with a generalised-momentum observer:
with p = J·θ̇ and u = τ_m − b·θ̇ − τ_c·σ(θ̇),

    ṙ = K·(u − ṗ − r)     →  r → τ_load with bandwidth K (rad/s),

integrated exactly over each sample interval for a piecewise-constant u and ṗ, so any
(irregular) sample times work; K = ∞ (the default) is the unfiltered inverse model, which
adds no delay to a contact's onset. θ̈ is the change of the mean velocities of the last
two sample intervals, θ̇ at the sample their extrapolation (a second-order backward
difference of the positions): exact for motion of constant acceleration, with one
difference of velocities where a direct inverse model would differentiate the
positions twice.

Choices (tested in tests/estimation/test_drive.py):

- **Coulomb near rest.** σ(θ̇) = clip(θ̇/ω_s, −1, 1). Below ω_s (``stick_speed_rad_s``) the
  friction torque lies anywhere in ±τ_c (a motor at rest holds whatever its friction can):
  its share 1 − |σ| of τ_c is an interval, added as uncertainty (its half-width as a 1σ,
  conservatively, as :mod:`cathsense.estimation.friction` does for a sticking cable) and
  not guessed.
- **Uncertainty grows with motion.** 1σ of the drive torque:
  σ_J·|θ̈|, σ_b·|θ̇|, σ_c·|σ|, the Coulomb interval, and J·|Δθ̈| (the change of the
  acceleration estimate over one sample: what the constant-acceleration differences miss
  at the start or end of a motion), with the encoder's quantisation through the
  differences. ``tension_std_N`` is this together with the torque reading's own noise
  (``tension_noise_N``); ``model_std_N`` is the drive part alone.
- **Bad samples.** A non-finite or wrongly shaped sample is marked invalid and the last
  valid reading is held (never NaN); the difference history restarts after it. A
  repeated time (Δt = 0) cannot be differenced: the new torque is read with the last
  sample's drive torque. After a gap longer than ``max_gap_s`` (or time running back) the
  differences restart and the speed is taken as unknown for that sample (the whole
  Coulomb interval, or the last sample's uncertainty if that is larger).

    obs = DriveObserver(DriveParams.from_robot(robot), robot.actuation)
    r = obs.update(t_s, position_rad, torque_Nm)      # (N, 3) arrays
    est.update(q, r.tension_N, t_s, tension_std_N=r.tension_std_N)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from cathsense.estimation import _drive_kernels as dk
from cathsense.robot import Actuation, Drive, Robot
from cathsense.util.types import FloatArray


def _field(x: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    a = np.broadcast_to(np.asarray(x, dtype=float), shape).copy()
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name}: must be finite and >= 0 (got {np.asarray(x)!r})")
    return a


@dataclass(frozen=True)
class DriveParams:
    """Per-motor drive parameters, motor side (SI), each (N, 3), with their 1σ.

    inertia_kg_m2 J, viscous_Nm_s_per_rad b, coulomb_Nm τ_c; *_std absolute 1σ.
    """

    inertia_kg_m2: FloatArray
    viscous_Nm_s_per_rad: FloatArray
    coulomb_Nm: FloatArray
    inertia_std: FloatArray
    viscous_std: FloatArray
    coulomb_std: FloatArray

    @classmethod
    def create(
        cls,
        n_units: int,
        inertia_kg_m2: ArrayLike,
        viscous_Nm_s_per_rad: ArrayLike,
        coulomb_Nm: ArrayLike,
        inertia_std: ArrayLike = 0.0,
        viscous_std: ArrayLike = 0.0,
        coulomb_std: ArrayLike = 0.0,
    ) -> DriveParams:
        """Each value broadcast to (n_units, 3); errors name the field."""
        shape = (n_units, 3)
        return cls(
            _field(inertia_kg_m2, shape, "inertia_kg_m2"),
            _field(viscous_Nm_s_per_rad, shape, "viscous_Nm_s_per_rad"),
            _field(coulomb_Nm, shape, "coulomb_Nm"),
            _field(inertia_std, shape, "inertia_std"),
            _field(viscous_std, shape, "viscous_std"),
            _field(coulomb_std, shape, "coulomb_std"),
        )

    @classmethod
    def from_drive(cls, drive: Drive, n_units: int) -> DriveParams:
        """Every motor as the description says, with its relative_std."""
        r = drive.relative_std
        return cls.create(
            n_units,
            drive.rotor_inertia_kg_m2,
            drive.viscous_Nm_s_per_rad,
            drive.coulomb_Nm,
            r * drive.rotor_inertia_kg_m2,
            r * drive.viscous_Nm_s_per_rad,
            r * drive.coulomb_Nm,
        )

    @classmethod
    def from_robot(cls, robot: Robot) -> DriveParams:
        return cls.from_drive(robot.drive, robot.n_units)

    @property
    def n_units(self) -> int:
        return int(self.inertia_kg_m2.shape[0])

    def torque(
        self, velocity_rad_s: FloatArray, accel_rad_s2: FloatArray, stick_speed_rad_s: float
    ) -> FloatArray:
        """The drive's own torque J·θ̈ + b·θ̇ + τ_c·σ(θ̇), any shape broadcasting with (N, 3)."""
        sig = np.clip(np.asarray(velocity_rad_s) / stick_speed_rad_s, -1.0, 1.0)
        return np.asarray(
            self.inertia_kg_m2 * accel_rad_s2
            + self.viscous_Nm_s_per_rad * velocity_rad_s
            + self.coulomb_Nm * sig,
            dtype=np.float64,
        )


@dataclass(frozen=True)
class ObserverConfig:
    """Settings of :class:`DriveObserver` (see the module docstring).

    bandwidth_rad_s: K of the momentum observer (math.inf: the unfiltered inverse model).
    stick_speed_rad_s: ω_s, below it the Coulomb torque is an interval.
    tension_noise_N: the torque reading's own 1σ, as tension (the estimator's noise model).
    position_resolution_rad: the encoder's step (0: exact positions).
    jerk_factor: weight of the one-sample change of the acceleration in the uncertainty.
    max_gap_s: a longer interval between samples restarts the differences.
    torque_sampling: "mean" — each torque reading is the drive's mean since the previous
    sample (a drive averaging its current over the sync period; the sim backend), read
    with the momentum change over the interval and its mean speed; "instant" — the torque
    at the sample's instant, read with θ̈ and θ̇ there.
    """

    bandwidth_rad_s: float = math.inf
    stick_speed_rad_s: float = 5e-3
    tension_noise_N: float = 0.08
    position_resolution_rad: float = 0.0
    jerk_factor: float = 1.0
    max_gap_s: float = 0.05
    torque_sampling: str = "mean"

    def __post_init__(self) -> None:
        if self.torque_sampling not in ("mean", "instant"):
            raise ValueError(
                f"torque_sampling: expected 'mean' or 'instant', got {self.torque_sampling!r}"
            )
        if not self.bandwidth_rad_s > 0:
            raise ValueError(f"bandwidth_rad_s: must be > 0, got {self.bandwidth_rad_s!r}")
        for name in ("stick_speed_rad_s", "max_gap_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        for name in ("tension_noise_N", "position_resolution_rad", "jerk_factor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class DriveReading:
    """One sample's cable tensions read through the drive model, all (N, 3).

    tension_N: η·G·τ̂_load/ρ; tension_std_N: its 1σ, reading noise and drive model
    together; model_std_N: the drive model's part alone; velocity_rad_s: θ̇ at the sample;
    accel_rad_s2: θ̈ at the sample; valid: False for a sample that could not be read (the
    last valid reading is held); moving: the motors' speed was known at this sample.
    """

    t_s: float
    tension_N: FloatArray
    tension_std_N: FloatArray
    model_std_N: FloatArray
    velocity_rad_s: FloatArray
    accel_rad_s2: FloatArray
    valid: bool = True
    speed_known: bool = field(default=True)


class DriveObserver:
    """Streaming drive model: ``update(t_s, position_rad (N, 3), torque_Nm (N, 3))``.

    params: :class:`DriveParams` (or a Robot: its description's ``drive``); actuation: the
    torque → tension map (default the robot's, required with DriveParams).
    """

    def __init__(
        self,
        params: DriveParams | Robot,
        actuation: Actuation | None = None,
        config: ObserverConfig | None = None,
    ) -> None:
        if isinstance(params, Robot):
            actuation = actuation or params.actuation
            params = DriveParams.from_robot(params)
        if actuation is None:
            raise ValueError("actuation: needed with DriveParams (or pass the Robot)")
        self.params = params
        self.actuation = actuation
        self.config = config or ObserverConfig()
        self._shape = (params.n_units, 3)
        self._c = float(actuation.tension_from_torque(np.array(1.0)))  # N per N·m
        self.reset()

    def reset(self) -> None:
        """Forget the history (the next sample is a first sample)."""
        z = np.zeros(self._shape)
        self._state = np.zeros((5, *self._shape))  # the compiled step's theta, wbar, omega, acc, r
        self._t: float | None = None  # time of the last valid sample
        self._theta: FloatArray | None = None
        self._wbar: FloatArray | None = None  # mean velocity over the last interval
        self._dt_prev = 0.0
        self._omega: FloatArray | None = None  # velocity at the last sample
        self._r: FloatArray | None = None  # load torque estimate
        self._drive_tau = z.copy()  # τ_m − τ̂_load of the last sample
        self._last = DriveReading(
            0.0, z.copy(), np.full(self._shape, self.config.tension_noise_N), z.copy(),
            z.copy(), z.copy(), valid=False, speed_known=False,
        )  # fmt: skip

    @property
    def last(self) -> DriveReading:
        return self._last

    def update(self, t_s: float, position_rad: ArrayLike, torque_Nm: ArrayLike) -> DriveReading:
        """One sample; returns the tensions and their uncertainty (see the module doc)."""
        # contiguous: a strided view would compile another specialisation mid-loop
        th = np.ascontiguousarray(position_rad, dtype=float)
        tau = np.ascontiguousarray(torque_Nm, dtype=float)
        ok = (
            th.shape == self._shape
            and tau.shape == self._shape
            and math.isfinite(t_s)
            and bool(np.all(np.isfinite(th)))
            and bool(np.all(np.isfinite(tau)))
        )
        if not ok:
            self._t = self._theta = self._wbar = self._omega = None  # restart the differences
            self._last = _replace_valid(self._last, float(t_s) if math.isfinite(t_s) else 0.0)
            return self._last
        p, cfg = self.params, self.config
        dt = math.inf if self._t is None else t_s - self._t
        if dt == 0.0 and self._last.valid:
            # a repeated time cannot be differenced: the last sample's drive torque, the
            # new torque reading, the state untouched
            tension = self._c * (tau - self._drive_tau)
            self._last = DriveReading(
                float(t_s), np.asarray(tension, dtype=np.float64), self._last.tension_std_N,
                self._last.model_std_N, self._last.velocity_rad_s, self._last.accel_rad_s2,
                valid=True, speed_known=self._last.speed_known,
            )  # fmt: skip
            return self._last
        known = self._theta is not None and 0.0 < dt <= cfg.max_gap_s
        st = self._state  # theta, wbar, omega, acc, r (N, 3) each, updated in place
        out = np.empty((4, *self._shape))
        dk.drive_step(
            th, tau, dt if known else 0.0, known, known and self._wbar is not None,
            self._omega is not None, self._r is not None, cfg.torque_sampling == "mean",
            cfg.bandwidth_rad_s, cfg.stick_speed_rad_s, cfg.jerk_factor,
            cfg.position_resolution_rad, cfg.tension_noise_N, self._c, p.inertia_kg_m2,
            p.viscous_Nm_s_per_rad, p.coulomb_Nm, p.inertia_std, p.viscous_std,
            p.coulomb_std, st[0], st[1], self._dt_prev, st[2], st[3], st[4],
            self._last.model_std_N, out,
        )  # fmt: skip
        # the state's presence as the numpy code kept it (None: undefined)
        self._t, self._theta, self._r = float(t_s), st[0], st[4]
        self._wbar = st[1] if known else None
        if known:
            self._dt_prev = dt
        self._omega = st[2] if known else None
        self._drive_tau = out[3]
        reading = DriveReading(
            float(t_s), out[0], out[1], out[2], st[2].copy(), st[3].copy(),
            valid=True, speed_known=known,
        )  # fmt: skip
        self._last = reading
        return reading


def _replace_valid(r: DriveReading, t_s: float) -> DriveReading:
    return DriveReading(
        t_s, r.tension_N, r.tension_std_N, r.model_std_N, r.velocity_rad_s, r.accel_rad_s2,
        valid=False, speed_known=False,
    )  # fmt: skip


__all__ = ["DriveObserver", "DriveParams", "DriveReading", "ObserverConfig"]
