"""The true robots of a sweep, and the calibration a lab would run on each.

Cases k = g·cases_per_robot … (g+1)·cases_per_robot − 1 share true robot g: its model
errors, its sensor noise and its cable friction μ are drawn from
``default_rng([seed, g, 1])``, so a robot, and its calibration, depend only on (spec, g).

The lab's calibration (``[estimator] baseline = "calibrated"``) is a free-motion sweep on
the true robot, fitted with :func:`cathsense.estimation.calibration.fit_calibration` on
the nominal one:

- **Path.** ``[calibration] legs`` legs of duration_s/legs each, alternately forward and
  backward along the same smooth path, so every pose is visited in both directions
  (friction needs that). On the forward path each unit's bending angle swings between
  beta_min_deg and beta_max_deg (unit i at 1 + i/2 cycles a leg) while its bending plane
  turns once, every unit with its own phase: u_i and v_i of every unit vary
  independently. Sampled at rate_Hz.
- **Plant.** The reference simulator's free equilibrium at each pose (cable lengths held;
  in free space that is its joints hold to ~2e-8 rad), solved once per distinct pose and
  warm along the path. The rod is loaded by the end tensions; the motors read the motor
  side, T_end·exp(μΘλ) with each cable's capstan state λ following its pull along the
  trajectory, stick at reversals included (:func:`cathsense.estimation.friction.
  plant_motor_tensions`, Θ = Σ_(k≤i) β_k as in the simulator's motors hold). Every sample
  has its own tension noise, the robot's σ_T.
- **Fit.** μ (friction), the stiffness scales and the residual baseline. The estimator
  gets q itself (the sweep's q is the shape), so ``q_from_motor_tension=False``. Where
  μ cannot be identified the fit is repeated without friction, and noted.
- **Validation.** The fit's residual is in-sample: on the calibration path it is about the
  noise, off it the baseline errs more. So the lab checks the calibration on a second
  free-motion sweep along another path (``validation_s``, two legs, other frequencies
  and phases), read with the fitted friction compensation as the estimator reads it:
  its ΔM rms per unit (the units not read uncompensated) is the prediction error that
  the χ² test takes as the calibration's residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cathsense.estimation.calibration import Calibration, CalibrationError, fit_calibration
from cathsense.estimation.friction import plant_motor_tensions
from cathsense.robot import Robot
from cathsense.sweep.spec import SweepSpec
from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class TrueRobot:
    """True robot g of a sweep: errors dE, dr, dL (N,) relative, noise σ_T (N), μ."""

    group: int
    robot: Robot
    noise_N: float
    dE: FloatArray
    dr: FloatArray
    dL: FloatArray
    mu: float


@dataclass(frozen=True)
class LabCalibration:
    """A lab calibration of one true robot: the fit (None if it failed) and a note."""

    calibration: Calibration | None
    note: str
    samples: int
    validation_rms_Nm: FloatArray | None = None  # (N,), the ΔM rms off the fit's path


def perturbed_robot(robot: Robot, dE: FloatArray, dr: FloatArray, dL: FloatArray) -> Robot:
    """The 'true' robot: each unit's modulus, hole radius and length scaled by (1 + d·) (N,)."""
    from dataclasses import replace

    units = tuple(
        replace(
            u,
            youngs_modulus=u.youngs_modulus * (1.0 + float(dE[i])),
            hole_radius=u.hole_radius * (1.0 + float(dr[i])),
            length=u.length * (1.0 + float(dL[i])),
        )
        for i, u in enumerate(robot.units)
    )
    return replace(robot, units=units)


def true_robot(spec: SweepSpec, group: int) -> TrueRobot:
    """True robot ``group`` (fixed draw order: changing it changes every sweep)."""
    n = spec.robot.n_units
    rng = np.random.default_rng([spec.seed, group, 1])
    noise = spec.tension_noise_N.sample(rng)
    dE = spec.youngs_modulus_rel.sample(rng, n)
    dr = spec.hole_radius_rel.sample(rng, n)
    dL = spec.length_rel.sample(rng, n)
    mu = spec.friction_mu.sample(rng)
    return TrueRobot(group, perturbed_robot(spec.robot, dE, dr, dL), noise, dE, dr, dL, mu)


def calibration_path(
    spec: SweepSpec, validation: bool = False
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Distinct poses of the forward leg (P, N, 2) rad, and the trajectory's pose indices.

    validation: the validation sweep's path (two legs, validation_s, other frequencies
    and phases)."""
    n = spec.robot.n_units
    duration = spec.calibration_validation_s if validation else spec.calibration_duration_s
    legs = 2 if validation else spec.calibration_legs
    per_leg = max(round(duration * spec.calibration_rate_Hz / legs), 4)
    f0, ph0 = (1.25, 1.0) if validation else (1.0, 0.0)
    s = np.linspace(0.0, 1.0, per_leg + 1)
    lo, hi = (math.radians(b) for b in spec.calibration_beta_deg)
    mid, amp = (lo + hi) / 2, (hi - lo) / 2
    q = np.zeros((s.size, n, 2))
    for i in range(n):
        ph = i * 2 * math.pi / 3 + ph0
        q[:, i, 1] = mid + amp * np.sin(2 * math.pi * (f0 + 0.5 * i) * s + ph)
        sign = (1.0 if i % 2 == 0 else -1.0) * (-1.0 if validation else 1.0)
        q[:, i, 0] = sign * 2 * math.pi * s + i * 2 * math.pi / n + ph0
    fwd = np.arange(s.size)
    order = [fwd if k % 2 == 0 else fwd[::-1] for k in range(legs)]
    idx = np.concatenate([order[0], *(leg[1:] for leg in order[1:])])
    return q, idx


def simulate_calibration(
    spec: SweepSpec, tr: TrueRobot, validation: bool = False
) -> tuple[FloatArray, FloatArray]:
    """The free-motion sweep on the true robot: q (T, N, 2) and motor-side readings (T, N, 3)."""
    from cathsense.sim import Simulator

    poses, idx = calibration_path(spec, validation)
    sim = Simulator(tr.robot)
    T_end = np.zeros((poses.shape[0], tr.robot.n_units, 3))
    for k, q in enumerate(poses):
        T_end[k] = sim.solve_joints(q, warm=k > 0).tensions_N
    q_t, T_t = poses[idx], T_end[idx]
    # the motors reeled the cables in to reach the first pose: all sliding towards them
    T_motor, _ = plant_motor_tensions(tr.robot, q_t, T_t, tr.mu, state0=1.0)
    rng = np.random.default_rng([spec.seed, tr.group, 3 if validation else 2])
    T_read = np.maximum(T_motor + tr.noise_N * rng.standard_normal(T_motor.shape), 0.0)
    return q_t, T_read


def calibrate(spec: SweepSpec, tr: TrueRobot) -> LabCalibration:
    """Simulate and fit the lab's calibration of ``tr`` (on the nominal robot)."""
    from cathsense.sim import SimulationError

    try:
        q, T = simulate_calibration(spec, tr)
    except SimulationError as exc:
        return LabCalibration(None, f"calibration sweep failed: {exc}", 0)
    note = ""
    try:
        cal = fit_calibration(spec.robot, q, T, friction=True, stiffness=True,
                              q_from_motor_tension=False)  # fmt: skip
    except CalibrationError as exc:
        note = f"friction not identified ({exc})"
        try:
            cal = fit_calibration(spec.robot, q, T, friction=False, stiffness=True,
                                  q_from_motor_tension=False)  # fmt: skip
        except CalibrationError as exc2:
            return LabCalibration(None, f"{note}; calibration failed: {exc2}", q.shape[0])
    val = None
    if spec.calibration_validation_s > 0:
        try:
            val = validate(spec, tr, cal)
        except SimulationError as exc:
            note = (note + "; " if note else "") + f"validation sweep failed: {exc}"
    return LabCalibration(cal, note, q.shape[0], val)


def validate(spec: SweepSpec, tr: TrueRobot, cal: Calibration) -> FloatArray:
    """ΔM rms per unit (N,) N·m of the calibrated baseline on the validation sweep, read
    as the estimator reads it (friction compensated; units read uncompensated left out,
    the estimator widens its noise for those itself)."""
    from cathsense.estimation.friction import FrictionState
    from cathsense.statics import driving_moments

    q, T = simulate_calibration(spec, tr, validation=True)
    base = cal.baseline(spec.robot)
    comp = cal.friction_compensation()
    state = None if comp is None else FrictionState(spec.robot, comp)
    n = spec.robot.n_units
    sq, count = np.zeros(n), np.zeros(n)
    for k in range(q.shape[0]):
        use = np.ones(n, dtype=bool)
        T_k = T[k]
        if state is not None:
            c = state.step(q[k], T[k])
            T_k = c.tensions_N
            if c.fallback is not None:
                use = ~c.fallback
        d = driving_moments(spec.robot, T_k) - base(q[k])
        sq[use] += np.sum(d[use] ** 2, axis=1) / 2
        count[use] += 1
    rms = np.sqrt(sq / np.maximum(count, 1))
    # a unit never read compensated: fall back on the fit's own residual
    return np.asarray(np.where(count > 0, rms, cal.rms_Nm), dtype=np.float64)


_CACHE: dict[tuple[Any, ...], tuple[TrueRobot, LabCalibration | None]] = {}


def robot_of_case(spec: SweepSpec, k: int) -> tuple[TrueRobot, LabCalibration | None]:
    """True robot of case k and, for the calibrated baseline, its calibration (cached per
    process: the cases of one robot share it; a robot split across chunks is computed in
    each, with the same result)."""
    g = k // spec.cases_per_robot
    key = (
        spec.robot_ref,
        spec.robot.name,
        spec.seed,
        spec.cases_per_robot,
        spec.tension_noise_N,
        spec.youngs_modulus_rel,
        spec.hole_radius_rel,
        spec.length_rel,
        spec.friction_mu,
        spec.estimator_baseline,
        spec.calibration_duration_s,
        spec.calibration_rate_Hz,
        spec.calibration_legs,
        spec.calibration_beta_deg,
        spec.calibration_validation_s,
        g,
    )
    hit = _CACHE.get(key)
    if hit is None:
        tr = true_robot(spec, g)
        cal = calibrate(spec, tr) if spec.estimator_baseline == "calibrated" else None
        hit = (tr, cal)
        if len(_CACHE) > 4:
            _CACHE.clear()
        _CACHE[key] = hit
    return hit
