"""Cable friction compensation: the capstan law, direction with hysteresis, stick policy.

PHYSICS.md §3: a cable sliding through its guide holes loses tension along its
wrap, T_end = T_motor·exp(−μ·Θ·sgn(ṡ)), with ṡ the cable pull rate (ṡ > 0: the
motor reels in, the holes' friction opposes it, so the end sees less than the
motor) and Θ the angle the cable path turns through.

Choices this module makes (tested in tests/friction/):

- **Which Θ.** Θ_i = Θ_shaft + Σ_(k<i) β_k + f·β_i for the cables of unit i. The
  default f = 1 is PHYSICS.md's end-disk wrap, and it is what the reference
  simulator's motors hold does (friction lumped between motor and end disk, the
  rod loaded by T_end). If friction is distributed along the holes instead, the
  mean-form observation reads the arc-mean of the tension, which is the mid-arc
  tension to second order ((1 − e^(−x))/x = e^(−x/2)·(1 + O(x²))): use f = 0.5. A
  calibrated μ is identified with the same convention, so with Θ_shaft = 0 the
  choice of f only rescales μ, not the compensated tension.
- **Direction.** sgn(ṡ) comes from the travel of each cable's geometric pull
  s_ij(q) (PHYSICS.md §2, what slides through the holes), not from a rate, so
  sampling jitter does not matter. A cable's sliding direction is committed once
  it has travelled ``band_m`` from its last extreme; a retreat from the extreme by
  more than ``noise_m`` but less than ``band_m`` is a reversal in progress: the
  cable sticks. At rest the last sliding direction is kept (static friction holds
  the tension profile the last slide left).
- **Stick policy.** While a cable sticks its end tension lies anywhere in
  [T·e^(−μ_s Θ), T·e^(+μ_s Θ)]. The compensation then returns the interval's
  geometric centre, which is T itself, i.e. exactly the uncompensated reading, and
  the half-width as an extra tension uncertainty. The estimator inflates its noise
  with it (a higher significance threshold) and marks the sample uncertain. So a
  reversal can never make the estimate worse than no compensation.
- **Unit policy** (``stick_policy="unit"``, the default). A unit is compensated all or
  nothing (:func:`unit_policy`): while any of its cables sticks, its three cables are
  read uncompensated with the stick interval as noise. A partly compensated unit can read
  a worse moment than none when μ is off.
- **Cable policy** (``stick_policy="cable"``). Only the stuck cable is read
  uncompensated; the sliding cables of its unit are compensated as usual. The stuck
  cable's end tension is unknown inside its stick interval, and its moment error is
  r_k·δ·v_kj, along that cable's own direction v_kj = (−sin φ, cos φ) only: the interval's
  half-width is ΔM's extra std along v_kj (a rank-one covariance r_k² h² v vᵀ,
  :attr:`Compensated.extra_cov_Nm2`), not across it, so a contact whose ΔM lies along a
  sliding cable is still seen. The half-width bounds the unknown friction force; it is
  not a fitted value (the reading stays the interval's centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cathsense.estimation.dm_noise import cable_directions
from cathsense.kinematics import cable_pulls, joints_from_pulls
from cathsense.kinematics.driving import cable_free_lengths
from cathsense.robot import Robot
from cathsense.util.types import FloatArray

IntArray = NDArray[np.int8]

STICK = 0  # direction code of a sticking (or not yet moving) cable
STICK_POLICIES = ("unit", "cable")


@dataclass(frozen=True)
class CapstanFriction:
    """The capstan law as a :class:`cathsense.statics.cables.CableFriction` hook.

    mu: kinetic friction coefficient (sliding). mu_static: bound of the stick
    interval (≥ mu; default mu). rate_deadband: |pull_rate| at or below it counts
    as sticking (the hook's input may be a rate in m/s or a direction code ±1/0).
    """

    mu: float
    mu_static: float | None = None
    rate_deadband: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"mu: must be finite and >= 0, got {self.mu}")
        if self.mu_static is not None and not (
            math.isfinite(self.mu_static) and self.mu_static >= self.mu
        ):
            raise ValueError(f"mu_static: must be finite and >= mu, got {self.mu_static}")
        if not (math.isfinite(self.rate_deadband) and self.rate_deadband >= 0):
            raise ValueError(f"rate_deadband: must be >= 0, got {self.rate_deadband}")

    @property
    def mu_stick(self) -> float:
        return self.mu if self.mu_static is None else self.mu_static

    def direction(self, pull_rate: ArrayLike) -> IntArray:
        """sgn(ṡ) with the dead band: +1 pulling, −1 releasing, 0 sticking; same shape."""
        r = np.asarray(pull_rate, dtype=float)
        d = np.where(r > self.rate_deadband, 1, np.where(r < -self.rate_deadband, -1, STICK))
        return np.asarray(d, dtype=np.int8)

    def end_tension(
        self, tension_motor_N: FloatArray, wrap_rad: FloatArray, pull_rate: FloatArray
    ) -> FloatArray:
        """T_end = T_motor·exp(−μΘ·sgn(ṡ)); sticking cables get T_motor (the interval's centre).

        All arguments broadcast, typically (..., N, 3).
        """
        d = self.direction(pull_rate)
        return np.asarray(
            np.asarray(tension_motor_N, float) * np.exp(-self.mu * np.asarray(wrap_rad) * d),
            dtype=np.float64,
        )

    def motor_tension(
        self, tension_end_N: ArrayLike, wrap_rad: ArrayLike, pull_rate: ArrayLike
    ) -> FloatArray:
        """Inverse of :meth:`end_tension` for sliding cables (a plant's motor-side tension)."""
        d = self.direction(pull_rate)
        return np.asarray(
            np.asarray(tension_end_N, float) * np.exp(self.mu * np.asarray(wrap_rad) * d),
            dtype=np.float64,
        )

    def stick_half_width(self, tension_motor_N: ArrayLike, wrap_rad: ArrayLike) -> FloatArray:
        """Half-width (N) of the end-tension interval of a sticking cable, conservative.

        The interval is [T·e^(−μ_s Θ), T·e^(μ_s Θ)] around its geometric centre T; the
        larger side, T·(e^(μ_s Θ) − 1), is returned.
        """
        T = np.asarray(tension_motor_N, float)
        return np.asarray(T * np.expm1(self.mu_stick * np.asarray(wrap_rad)), dtype=np.float64)


def cable_wrap(
    robot: Robot, q: ArrayLike, shaft_wrap_rad: float = 0.0, own_fraction: float = 1.0
) -> FloatArray:
    """Wrap angle Θ_ij = Θ_shaft + Σ_(k<i) β_k + f·β_i (rad); q (..., N, 2) → (..., N, 3).

    A cable on a circular arc turns through the arc's bending angle whatever its
    hole angle, so the three cables of a unit share Θ.
    """
    qa = np.asarray(q, dtype=float)
    if qa.shape[-2:] != (robot.n_units, 2):
        raise ValueError(f"q: expected (..., {robot.n_units}, 2), got {qa.shape}")
    if not (math.isfinite(shaft_wrap_rad) and shaft_wrap_rad >= 0):
        raise ValueError(f"shaft_wrap_rad: must be finite and >= 0, got {shaft_wrap_rad}")
    if not 0.0 <= own_fraction <= 1.0:
        raise ValueError(f"own_fraction: must lie in [0, 1], got {own_fraction}")
    beta = qa[..., 1]
    before = np.cumsum(beta, axis=-1) - beta
    theta = shaft_wrap_rad + before + own_fraction * beta
    return np.asarray(np.repeat(theta[..., None], 3, axis=-1), dtype=np.float64)


def stick_compliance_m_per_N(robot: Robot) -> FloatArray:
    """Compliance ℓ_in/(E·A) (m/N) of each unit's cables inside the robot, (N, 1).

    While a cable sticks in its holes no cable crosses from the motor side into the robot,
    so a pull the shape imposes (the geometric s_ij) stretches only the segment inside,
    ℓ_in = Σ_(k≤i) L_k (the reference simulator's stuck cable, :mod:`cathsense.sim.friction`).
    A motor that follows the pull also swings the motor-side tension, which only shortens
    the travel: ℓ_in alone is the conservative bound.
    """
    return np.asarray(np.cumsum(robot.lengths)[:, None] / robot.cables.axial_stiffness)


def stretch_tension(
    robot: Robot, tension_motor_N: ArrayLike, tension_end_N: ArrayLike
) -> FloatArray:
    """The uniform tension (N) that stretches a cable as much as its two segments, (..., N, 3).

    With friction lumped between the motor side (ℓ_routed at T_motor) and the robot (ℓ_in at
    T_end, :func:`stick_compliance_m_per_N`), the cable stretches by
    (ℓ_routed·T_motor + ℓ_in·T_end)/(E·A). Reading q from motor angles with T_motor alone
    misplaces it by ℓ_in·(T_motor − T_end)/(E·A) of pull, a direction-dependent error;
    pass this tension instead (:func:`cathsense.kinematics.joints_from_motor_angles`).
    """
    l_in = np.cumsum(robot.lengths)[:, None]
    l_out = robot.cables.routed_length
    Tm = np.asarray(tension_motor_N, float)
    Te = np.asarray(tension_end_N, float)
    return np.asarray((l_out * Tm + l_in * Te) / (l_out + l_in), dtype=np.float64)


def reread_joints(
    robot: Robot, q: ArrayLike, tension_motor_N: ArrayLike, tension_end_N: ArrayLike
) -> FloatArray:
    """q read from motor angles with T_motor, re-read with both segments' stretch, (..., N, 2).

    q (..., N, 2) as the runtime reads it (motor angles and the motor-side tensions);
    tensions (..., N, 3). The same as re-reading the motor angles with
    :func:`stretch_tension`, without them: the wound length w follows from the pulls and
    T_motor (kinematics.driving: s = w − (ℓ_free − w)·T/EA), up to the pulls' common mode,
    which the joint reading drops; that enters only as common mode × ΔT/EA/r (a 5 µm
    common mode at ΔT = 4 N: 2e-6 rad, a change of ΔM of 1e-4 N·mm).
    """
    Tm = np.asarray(tension_motor_N, dtype=float)
    Ts = stretch_tension(robot, Tm, tension_end_N)
    s = cable_pulls(robot, np.asarray(q, dtype=float))
    free = cable_free_lengths(robot)[:, None]
    e_m = Tm / robot.cables.axial_stiffness
    e_s = Ts / robot.cables.axial_stiffness
    wound = (s + free * e_m) / (1.0 + e_m)
    return np.asarray(joints_from_pulls(robot, wound * (1.0 + e_s) - free * e_s), dtype=np.float64)


def stick_travel_m(
    robot: Robot, tension_N: ArrayLike, mu: float, wrap_rad: ArrayLike
) -> FloatArray:
    """Pull travel (m) a reversal needs before the cable slides again, (..., N, 3).

    Stuck in its holes, the end tension must swing by T·(e^(2μΘ) − 1) relative to the
    motor side before the capstan reverses; the compliance of the cable inside the robot
    (:func:`stick_compliance_m_per_N`) turns that into pull travel. Doubled as a margin for
    the backbone's own compliance, which this neglects.
    """
    T = np.asarray(tension_N, float)
    comp = stick_compliance_m_per_N(robot)
    return np.asarray(
        2.0 * np.abs(T) * np.expm1(2.0 * mu * np.asarray(wrap_rad)) * comp, dtype=np.float64
    )


@dataclass(frozen=True)
class FrictionCompensation:
    """What the estimator needs to undo cable friction.

    capstan: the law and its μ. shaft_wrap_rad: the catheter shaft's wrap (robot
    parameter). own_fraction: see :func:`cable_wrap`. band_m: travel hysteresis of
    the direction (m); None: :func:`stick_travel_m` per cable and sample, at least
    ``min_band_m``. noise_m: a retreat smaller than this is pull-reading noise, not a
    reversal. mu_std: the calibration's standard error of μ, added to the tension
    noise as T·Θ·mu_std. stick_policy: "unit" (a unit with a stuck cable is read
    uncompensated, :func:`unit_policy`) or "cable" (only the stuck cable; module doc).
    """

    capstan: CapstanFriction
    shaft_wrap_rad: float = 0.0
    own_fraction: float = 1.0
    band_m: float | None = None
    min_band_m: float = 20e-6
    noise_m: float = 5e-6
    mu_std: float = 0.0
    stick_policy: str = "unit"

    def __post_init__(self) -> None:
        if self.stick_policy not in STICK_POLICIES:
            raise ValueError(f"stick_policy: expected 'unit' or 'cable', got {self.stick_policy!r}")
        if not (math.isfinite(self.shaft_wrap_rad) and self.shaft_wrap_rad >= 0):
            raise ValueError(f"shaft_wrap_rad: must be finite and >= 0, got {self.shaft_wrap_rad}")
        if not 0.0 <= self.own_fraction <= 1.0:
            raise ValueError(f"own_fraction: must lie in [0, 1], got {self.own_fraction}")
        if self.band_m is not None and not (math.isfinite(self.band_m) and self.band_m > 0):
            raise ValueError(f"band_m: must be > 0, got {self.band_m}")
        if not (self.min_band_m > 0 and self.noise_m >= 0 and self.noise_m < self.min_band_m):
            raise ValueError("min_band_m must be > 0 and noise_m in [0, min_band_m)")
        if not (math.isfinite(self.mu_std) and self.mu_std >= 0):
            raise ValueError(f"mu_std: must be finite and >= 0, got {self.mu_std}")

    def wrap(self, robot: Robot, q: ArrayLike) -> FloatArray:
        return cable_wrap(robot, q, self.shaft_wrap_rad, self.own_fraction)

    def band(self, robot: Robot, tension_N: FloatArray, wrap_rad: FloatArray) -> FloatArray:
        """Direction hysteresis (m), (N, 3)."""
        if self.band_m is not None:
            return np.full(np.shape(tension_N), self.band_m)
        return np.maximum(
            stick_travel_m(robot, tension_N, self.capstan.mu_stick, wrap_rad), self.min_band_m
        )


class PullDirection:
    """Stateful sliding direction of every cable from its pull travel (see module doc).

    update(pulls (N, 3), band (N, 3)) → direction codes (N, 3): +1, −1 or 0 (stick).
    """

    def __init__(self, shape: tuple[int, ...], noise_m: float) -> None:
        self._shape = shape
        self._noise = noise_m
        self.reset()

    def reset(self) -> None:
        self._dir = np.zeros(self._shape, dtype=np.int8)  # committed direction, 0 = none yet
        self._ext = np.full(self._shape, np.nan)  # extreme pull in the committed direction
        self._ref = np.full(self._shape, np.nan)  # start pull while no direction is committed
        self._opp = np.full(self._shape, np.nan)  # opposite extreme since the last extreme
        self.reversals = np.zeros(self._shape, dtype=np.int64)

    def update(
        self, pulls: FloatArray, band: FloatArray, noise: FloatArray | None = None
    ) -> IntArray:
        """noise (N, 3): per-cable tolerance (default the constructor's noise_m)."""
        s = np.asarray(pulls, dtype=float)
        first = np.isnan(self._ref) & (self._dir == 0)
        self._ref = np.where(first, s, self._ref)
        d = self._dir
        # no direction yet: commit once the cable has travelled a band from where it started
        start = d == 0
        up0 = start & (s - self._ref >= band)
        dn0 = start & (self._ref - s >= band)
        # sliding: follow the extreme; a new extreme resets the opposite one
        ext = np.where(d == 1, np.fmax(self._ext, s), np.where(d == -1, np.fmin(self._ext, s), s))
        moved = ext != self._ext
        opp = np.where(moved, s, np.where(d == 1, np.fmin(self._opp, s), np.fmax(self._opp, s)))
        retreat = np.where(d == 1, ext - s, np.where(d == -1, s - ext, 0.0))
        # a reversal commits after a band's retreat, and only while the cable is still
        # moving the new way (at its opposite extreme): a cable that turns back inside
        # the band returns along the same stick branch and is not flipped
        flip = (d != 0) & (retreat >= band) & (s == opp)
        new_d = np.where(up0, 1, np.where(dn0, -1, np.where(flip, -d, d))).astype(np.int8)
        self.reversals += flip
        self._ext = np.where(up0 | dn0 | flip, s, ext)
        self._opp = np.where(up0 | dn0 | flip, s, opp)
        self._dir = new_d
        tol = self._noise if noise is None else noise
        stick = (new_d == 0) | (~flip & (retreat > tol))
        return np.asarray(np.where(stick, STICK, new_d), dtype=np.int8)


def pull_directions(
    robot: Robot, q: ArrayLike, band_m: float | ArrayLike, noise_m: float = 5e-6
) -> tuple[IntArray, NDArray[np.int64]]:
    """Direction codes (T, N, 3) of a log q (T, N, 2), and each cable's reversal count (N, 3)."""
    qa = np.asarray(q, dtype=float)
    s = cable_pulls(robot, qa)
    band = np.broadcast_to(np.asarray(band_m, dtype=float), s.shape)
    tracker = PullDirection(s.shape[1:], noise_m)
    out = np.zeros(s.shape, dtype=np.int8)
    for k in range(s.shape[0]):
        if np.all(np.isfinite(s[k])):
            out[k] = tracker.update(s[k], band[k])
    return out, tracker.reversals


@dataclass(frozen=True)
class Compensated:
    """One sample's friction-compensated tensions (N, 3), extra noise std (N, 3) N, the
    tracker's directions (N, 3), the units read uncompensated (N,) bool (some of their
    cables stick, unit policy: :meth:`FrictionState.step`), and the extra std's ΔM
    covariance (N, 2, 2) N²·m² (unit policy: isotropic, the trace r_k² Σ_j h_kj² on both
    components; cable policy: r_k² Σ_j h_kj² v_kj v_kjᵀ)."""

    tensions_N: FloatArray
    extra_std_N: FloatArray
    direction: IntArray
    fallback: NDArray[np.bool_] | None = None
    extra_cov_Nm2: FloatArray | None = None

    @property
    def sticking(self) -> bool:
        return bool(np.any(self.direction == STICK))


def unit_policy(direction: ArrayLike) -> tuple[IntArray, NDArray[np.bool_]]:
    """The direction codes to compensate with, (N, 3), and the units left uncompensated (N,).

    A unit is compensated all or nothing: if any of its cables sticks, all three are read
    uncompensated (code STICK). Why: a unit's driving moment sees only the differential
    part of its cable errors; uncompensated, the errors μΘ·T_j·d_j partly cancel in it.
    Compensating some cables and not others breaks that cancellation, and with a μ off
    its true value (a cable flagged as stuck through a phase while the others are
    compensated) the moment can come out worse than uncompensated. All three cables of a
    unit share Θ, so compensating them together with μ' scales each cable's error, and
    so the moment's, by |1 − μ'/μ| to first order: never worse than none for 0 ≤ μ' ≤ 2μ.
    """
    d = np.asarray(direction, dtype=np.int8)
    fallback = np.any(d == STICK, axis=-1)
    return np.asarray(np.where(fallback[..., None], STICK, d), dtype=np.int8), fallback


class FrictionState:
    """The estimator's per-log friction state: a :class:`PullDirection` and the compensation."""

    def __init__(self, robot: Robot, comp: FrictionCompensation) -> None:
        self.robot = robot
        self.comp = comp
        self.tracker = PullDirection((robot.n_units, 3), comp.noise_m)
        # the robot's constants, once (its properties build their arrays on every call)
        phi = robot.hole_angles
        self._r = robot.hole_radii
        self._dirs = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (N, 3, 2)
        self._compliance = stick_compliance_m_per_N(robot)
        v = cable_directions(robot)
        self._vv = v[..., :, None] * v[..., None, :]  # (N, 3, 2, 2)

    def reset(self) -> None:
        self.tracker.reset()

    def step(self, q: FloatArray, tension_motor_N: FloatArray) -> Compensated:
        """Compensate one valid sample: q (N, 2), motor-side tensions (N, 3).

        Unit policy: units with a sticking cable are read uncompensated
        (:func:`unit_policy`), with the stick interval's half-width as extra noise on all
        their cables (a sliding cable's end tension lies inside that interval too), taken
        isotropic in ΔM. Cable policy: only the sticking cables are read uncompensated,
        their half-width as extra noise along their own direction in ΔM.
        """
        qa = np.asarray(q, dtype=float)
        n = self.robot.n_units
        if qa.shape != (n, 2):
            raise ValueError(f"q: expected ({n}, 2), got {qa.shape}")
        Tm = np.asarray(tension_motor_N, dtype=float)
        comp = self.comp
        # cable_wrap, stick_travel_m, FrictionCompensation.band and cable_pulls, inlined
        # with the robot's constants
        beta = qa[:, 1]
        theta = comp.shaft_wrap_rad + (np.cumsum(beta) - beta) + comp.own_fraction * beta
        wrap = np.repeat(theta[:, None], 3, axis=1)
        travel = 2.0 * np.abs(Tm) * np.expm1(2.0 * comp.capstan.mu_stick * wrap) * self._compliance
        if comp.band_m is not None:
            band = np.full(Tm.shape, comp.band_m)
        else:
            band = np.maximum(travel, comp.min_band_m)
        # the reading-noise tolerance never exceeds an eighth of the physical stick travel
        # (at a quarter a reversal could pass half-way unflagged, where compensating stops
        # beating none):
        # a slack, barely wrapped cable reverses within microns
        noise = np.minimum(comp.noise_m, 0.0625 * travel)
        W = np.cumsum(np.stack([beta * np.cos(qa[:, 0]), beta * np.sin(qa[:, 0])], axis=-1), 0)
        pulls = self._r[:, None] * np.einsum("njc,nc->nj", self._dirs, W)
        d = self.tracker.update(pulls, band, noise)
        if self.comp.stick_policy == "cable":
            d_use, fallback = d, np.zeros(self.robot.n_units, dtype=bool)
        else:
            d_use, fallback = unit_policy(d)
        cap = self.comp.capstan
        T = cap.end_tension(tension_motor_N, wrap, d_use.astype(float))
        extra = np.where(d_use == STICK, cap.stick_half_width(tension_motor_N, wrap), 0.0)
        if self.comp.mu_std > 0:
            extra = np.hypot(extra, T * wrap * self.comp.mu_std)
        extra = np.asarray(extra, dtype=np.float64)
        r2 = (self._r**2)[:, None, None]
        if self.comp.stick_policy == "cable":  # dM_cov(robot, extra, floor_N=0)
            cov = r2 * np.sum((extra * extra)[..., None, None] * self._vv, axis=1)
        else:
            cov = r2 * np.sum(extra**2, axis=1)[:, None, None] * np.eye(2)
        return Compensated(T, extra, d, fallback, np.asarray(cov, dtype=np.float64))


def plant_motor_tensions(
    robot: Robot,
    q: ArrayLike,
    tension_end_N: ArrayLike,
    mu: float,
    shaft_wrap_rad: float = 0.0,
    own_fraction: float = 1.0,
    state0: ArrayLike | float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """A reference plant: motor-side tensions along a trajectory, with stick at reversals.

    q (T, N, 2) the shape actually taken, tension_end_N (T, N, 3) the tensions the
    structure needs (a frictionless solve). Each cable carries a capstan state
    λ ∈ [−1, 1] (+1: fully sliding while pulled, −1: while released) that moves with
    the geometric pull by Δλ = 2·Δs / travel, travel = T·(e^(2μΘ) − 1)·ℓ_in/(E·A): the
    tension swing a reversal needs, stretched through the compliance of the cable inside
    the robot (:func:`stick_compliance_m_per_N`; a Dahl-like stick, linear in travel).
    T_motor = T_end·exp(μΘλ).
    Returns (T_motor (T, N, 3), λ (T, N, 3)). state0: λ before the first sample.
    """
    qa = np.asarray(q, dtype=float)
    Te = np.asarray(tension_end_N, dtype=float)
    if qa.ndim != 3 or Te.shape != (*qa.shape[:2], 3):
        raise ValueError(
            f"q (T, N, 2) and tension_end_N (T, N, 3) expected, got {qa.shape}, {Te.shape}"
        )
    wrap = cable_wrap(robot, qa, shaft_wrap_rad, own_fraction)
    s = cable_pulls(robot, qa)
    comp = stick_compliance_m_per_N(robot)
    lam = np.zeros_like(Te)
    cur = np.broadcast_to(np.asarray(state0, dtype=float), Te.shape[1:]).copy()
    for k in range(Te.shape[0]):
        if k > 0:
            travel = np.maximum(np.abs(Te[k]) * np.expm1(2.0 * mu * wrap[k]) * comp, 1e-12)
            cur = np.clip(cur + 2.0 * (s[k] - s[k - 1]) / travel, -1.0, 1.0)
        lam[k] = cur
    return np.asarray(Te * np.exp(mu * wrap * lam), dtype=np.float64), lam
