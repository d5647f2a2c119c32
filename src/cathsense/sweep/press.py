"""A contact held as a real one is: approach, press, hold at 1 kHz; and its estimation.

**The approach.** The robot reaches the contact pose q moving in free space: its joint
variables travel ``[contact] approach_deg`` (the largest unit's (u, v) step) in
``approach_samples`` steps, in the direction that moves the contact point against the
contact force (for a force: the least-squares joint step of units 1…c; for a pure moment:
unit c bending against it), so the press is that motion continued into the contact. Each
cable slides in the direction of that motion, and its capstan friction acts.

**The plant's tensions.** The rod is loaded by the end tensions T_end: along the approach
the true robot's quasi-static free tensions, offset to meet the reference's free solve at
q; during the hold the reference's loaded solve. The motors read the motor side,
T_motor = T_end·exp(μΘλ) (PHYSICS.md §3; Θ = Σ_(k≤i) β_k as in the simulator's motors
hold), λ each cable's capstan state, which follows the cable's pull along the approach,
stick at reversals included (:func:`cathsense.estimation.friction.plant_motor_tensions`),
from a random state before it. With the cable lengths held, λ keeps its value in the hold.

**The readings.** Every sample, approach and hold (``hold_ms`` samples at 1 kHz), has its
own noise of the robot's σ_T. The estimator sees them all in order, so its direction
tracker, hysteresis and debounce act as at run time; a tare is the mean of ``hold_ms``
free samples at q before the contact (and sees no approach).

**The test's covariance** (:mod:`cathsense.estimation.uncertainty`): the estimator's χ²
test gets the tension noise combined with the baseline's remaining model uncertainty,
the description's prior (model baseline) or the calibration's residual (calibrated).
A cable stuck in its holes (``[estimator] stick_policy``, default "cable") widens ΔM's
covariance along its own direction only (:mod:`cathsense.estimation.dm_noise`), in the
estimator's test, the cumulative test and the solves' weights alike.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cathsense.estimation import (
    ContactEstimate,
    ContactEstimator,
    EstimatorConfig,
    ObservationModel,
    dM_noise_std,
)
from cathsense.estimation.dm_noise import isotropic_cov, weights
from cathsense.estimation.friction import FrictionState, cable_wrap, plant_motor_tensions
from cathsense.estimation.uncertainty import (
    ModelPrior,
    PriorSensitivity,
    cumulative_chi2,
    cumulative_cov,
    equivalent_tension_std,
    residual_moment_std,
)
from cathsense.kinematics import arc_points, q_from_uv, uv_from_q
from cathsense.statics import QuasiStaticModel
from cathsense.sweep.lab import LabCalibration, TrueRobot
from cathsense.sweep.spec import SweepSpec
from cathsense.util.types import FloatArray

# Switch of the χ² test's covariance: False gives the estimator one effective tension std
# (EstimatorConfig.tension_noise_N = the largest unit's), True passes the per-cable std
# (N, 3) with every sample (ContactEstimator.update(..., tension_std_N=...), once the
# estimator has that argument).
PER_SAMPLE_STD = False
# An estimator that chooses its own model (``model=``, default rod when no observation is
# given) is asked for the linear one: the rod observation is the refinement below.
_MODEL_KW: dict[str, Any] = (
    {"model": "linear"}
    if "model" in inspect.signature(ContactEstimator.__init__).parameters
    else {}
)
FD_RAD = 1e-6


@dataclass(frozen=True)
class Press:
    """Where and how the contact is pressed: q (N, 2), unit (0-based), σ, the force's
    direction d (3,) in {0}, the moment (3,) N·m in {0}, kind "force" or "moment"."""

    q: FloatArray
    unit: int
    sigma: float
    direction: FloatArray
    moment_Nm: FloatArray
    kind: str


@dataclass(frozen=True)
class Readings:
    """The samples the estimator sees: q (K, N, 2), motor-side tensions (K, N, 3), the index
    of the first hold sample, and the tare readings (H, N, 3) at q before the contact."""

    q: FloatArray
    tensions_N: FloatArray
    first_hold: int
    tare_N: FloatArray


def approach_step(robot: Any, press: Press, approach_rad: float) -> FloatArray:
    """The approach's total (u, v) step (N, 2): moves the contact point against the force."""
    n = robot.n_units
    c = press.unit
    uv = uv_from_q(press.q)
    step = np.zeros((n, 2))
    if approach_rad == 0.0:
        return step
    if press.kind == "moment" and np.any(press.moment_Nm):
        from cathsense.kinematics import forward

        m = forward(robot, press.q)[c][:3, :3].T @ press.moment_Nm  # in {c−1}
        step[c] = (-m[1], m[0])  # bending about −m̂: (u, v) along (a_y, −a_x), a = −m̂
    else:
        p0 = arc_points(robot, press.q, c, np.array([press.sigma]))[0, :3, 3]
        J = np.zeros((3, 2 * (c + 1)))
        for j in range(2 * (c + 1)):
            d = uv.copy()
            d[j // 2, j % 2] += FD_RAD
            J[:, j] = (arc_points(robot, q_from_uv(d), c, np.array([press.sigma]))[0, :3, 3]
                       - p0) / FD_RAD  # fmt: skip
        step[: c + 1] = (np.linalg.pinv(J) @ -press.direction).reshape(c + 1, 2)
    big = float(np.max(np.linalg.norm(step, axis=1)))
    return step * (approach_rad / big) if big > 0 else step


def simulate_press(
    spec: SweepSpec,
    tr: TrueRobot,
    press: Press,
    truth: Any,
    state0: FloatArray,
    e_app: FloatArray,
    e_hold: FloatArray,
    e_tare: FloatArray,
) -> Readings:
    """The readings of one case (see the module doc). e_*: standard normal samples,
    (approach_samples + 1, N, 3), (hold_ms, N, 3), (hold_ms, N, 3); state0 (N, 3) λ."""
    robot = tr.robot
    n_app = spec.contact_approach_samples
    step = approach_step(robot, press, math.radians(spec.contact_approach_deg))
    uv = uv_from_q(press.q)
    frac = np.linspace(1.0, 0.0, n_app + 1)  # fraction of the step still to go
    q_app = q_from_uv(uv[None] - frac[:, None, None] * step[None])
    q_app[:, :, 1] = np.minimum(q_app[:, :, 1], robot.beta_max)
    q_app[-1] = press.q
    qs = QuasiStaticModel(robot)
    offset = truth.free_tensions_N - qs.tensions(press.q)
    T_app = np.maximum(np.stack([qs.tensions(x) for x in q_app]) + offset, 0.0)
    T_motor_app, lam = plant_motor_tensions(robot, q_app, T_app, tr.mu, state0=state0)
    wrap = cable_wrap(robot, press.q, 0.0, 1.0)
    factor = np.exp(tr.mu * wrap * lam[-1])
    T_motor_hold = truth.tensions_N * factor
    n_hold = e_hold.shape[0]
    q_all = np.concatenate([q_app, np.repeat(press.q[None], n_hold, axis=0)])
    T_all = np.concatenate([T_motor_app, np.repeat(T_motor_hold[None], n_hold, axis=0)])
    noise = tr.noise_N * np.concatenate([e_app, e_hold])
    # cables only pull: a reading cannot go below zero
    T_read = np.maximum(T_all + noise, 0.0)
    tare = np.maximum(truth.free_tensions_N * factor + tr.noise_N * e_tare, 0.0)
    return Readings(q_all, T_read, n_app + 1, tare)


_SHARED: dict[tuple[Any, ...], Any] = {}


def _shared(spec: SweepSpec, what: str) -> Any:
    """Per-process objects of a spec: the observation model, the rod model, the prior."""
    key = (what, spec.robot_ref, spec.robot.name, spec.estimator_observation,
           spec.youngs_modulus_rel, spec.hole_radius_rel, spec.length_rel)  # fmt: skip
    hit = _SHARED.get(key)
    if hit is None:
        if what == "obs":
            hit = None
            if spec.estimator_observation == "cosserat":
                from cathsense.sim.linearise import CosseratObservationModel

                hit = CosseratObservationModel(spec.robot)
        elif what == "rod":
            from cathsense.estimation.rod_model import RodModel

            # the linear estimate re-solved on the rod model of the NOMINAL robot (cables
            # held, as the robot holds them), so model errors still apply
            hit = RodModel(spec.robot) if spec.estimator_observation == "rod" else None
        else:
            prior = ModelPrior(spec.youngs_modulus_rel.rms(), spec.hole_radius_rel.rms(),
                               spec.length_rel.rms())  # fmt: skip
            hit = PriorSensitivity(spec.robot, prior)
        if len(_SHARED) > 12:
            _SHARED.clear()
        _SHARED[key] = (hit,)
        return hit
    return hit[0]


def uncertainty_mode(spec: SweepSpec) -> str:
    """The resolved ``[estimator] uncertainty``."""
    if spec.estimator_uncertainty != "auto":
        return spec.estimator_uncertainty
    return {"model": "prior", "calibrated": "residual"}.get(spec.estimator_baseline, "none")


def tension_std(spec: SweepSpec, lab: LabCalibration | None, q: FloatArray) -> FloatArray:
    """Per-cable tension std (N, 3) N the χ² test assumes at q."""
    robot = spec.robot
    mode = uncertainty_mode(spec)
    if mode == "prior":
        m = _shared(spec, "prior").moment_std(q)
        return equivalent_tension_std(robot, m, spec.estimator_noise_N)
    if mode == "residual":
        if lab is None or lab.calibration is None:
            raise ValueError("estimator.uncertainty 'residual' needs baseline 'calibrated'")
        # the residual already holds the calibration sweep's tension noise; off the fit's
        # path the baseline errs more: the validation sweep's rms (cathsense.sweep.lab)
        m = residual_moment_std(lab.calibration.rms_Nm)
        if lab.validation_rms_Nm is not None:
            m = np.maximum(m, lab.validation_rms_Nm)
        return np.maximum(equivalent_tension_std(robot, m, 0.0), 1e-4)
    return np.full((robot.n_units, 3), spec.estimator_noise_N)


class CumulativeTest:
    """``[estimator] test = "cumulative"``: the contacted unit from the cumulative moments'
    χ² (:func:`cathsense.estimation.uncertainty.cumulative_chi2`) with the estimator's
    own entry threshold, release ratio and debounces, sample by sample."""

    def __init__(self, cfg: EstimatorConfig, cov_S: FloatArray) -> None:
        self.cfg, self.cov = cfg, cov_S
        self.on = np.zeros(cov_S.shape[0], dtype=bool)
        self.below = np.zeros(cov_S.shape[0], dtype=np.int64)
        self.reported = self.candidate = self.count = 0

    def update(self, dM: FloatArray, extra_var: FloatArray | None = None) -> int:
        """One sample's ΔM (N, 2); extra_var (N,) or (N, 2, 2): ΔM's variance or covariance
        the estimator added this sample (a sticking cable's interval), summed into S like
        the noise."""
        cov = self.cov if extra_var is None else cumulative_cov(self.cov, extra_var)
        chi2 = cumulative_chi2(dM, cov)
        on_th = self.cfg.chi2_on
        raw = 0
        off_th = on_th * self.cfg.release_ratio
        for i in range(chi2.size):
            if self.on[i]:  # released after release_debounce samples in a row below
                self.below[i] = self.below[i] + 1 if chi2[i] <= off_th else 0
                self.on[i] = self.below[i] < self.cfg.release_debounce
            else:
                self.on[i], self.below[i] = chi2[i] > on_th, 0
            if self.on[i]:
                raw = i + 1
        if raw == self.reported:
            self.count = 0
        else:
            if raw == self.candidate:
                self.count += 1
            else:
                self.candidate, self.count = raw, 1
            if self.count >= self.cfg.debounce:
                self.reported, self.count = raw, 0
        return self.reported


def _estimate_for_unit(
    spec: SweepSpec,
    e: ContactEstimate,
    unit: int,
    q: FloatArray,
    std: FloatArray,
    whiten: FloatArray | None = None,
) -> ContactEstimate:
    """The estimate with contacted unit ``unit`` (1-based; 0 = none) from the same ΔM,
    through the estimator's public solvers (constant-curvature observation); ΔM's noise
    std (N,), or its whitening (N, 2, 2) where given."""
    from cathsense.estimation import ConstantCurvatureObservation, bind_observation
    from cathsense.estimation.solve import solve_point_force, solve_pure_moment

    if unit == e.contact_unit:
        return e
    blank = replace(e, contact_unit=unit, torque_local=np.zeros(2), torque_base=np.zeros(3),
                    observable=False, force_base=None, contact_s=None, contact_s_std=None,
                    torque_origin_base=None)  # fmt: skip
    if unit == 0:
        return blank
    c = unit - 1
    frames, uv, sens = bind_observation(spec.robot, ConstantCurvatureObservation(spec.robot), q)
    try:
        mom = solve_pure_moment(sens, frames, e.dM, c)
    except np.linalg.LinAlgError:
        return blank
    out = replace(blank, torque_local=mom.torque_local, torque_base=mom.torque_base)
    if c >= 1:
        sol = solve_point_force(sens, frames, uv, spec.robot.lengths, e.dM, c, std, whiten=whiten)
        vals = (sol.force_base, sol.torque_origin_base)
        if all(np.all(np.isfinite(v)) for v in vals) and math.isfinite(sol.sigma):
            out = replace(out, observable=True, force_base=sol.force_base,
                          contact_s=sol.sigma, contact_s_std=sol.sigma_std,
                          torque_origin_base=sol.torque_origin_base)  # fmt: skip
    return out


def _cumulative_cov(
    spec: SweepSpec, lab: LabCalibration | None, q: FloatArray, T_std: FloatArray
) -> FloatArray:
    """Covariance (N, 2, 2) of the cumulative moments the cumulative test assumes at q."""
    robot = spec.robot
    noise_var = (robot.hole_radii * spec.estimator_noise_N) ** 2 * 1.5
    if uncertainty_mode(spec) == "prior":
        return cumulative_cov(_shared(spec, "prior").cumulative_cov(q), noise_var)
    # per-unit isotropic ΔM variance (residual or noise only), independent across units
    var = (robot.hole_radii * T_std[:, 0]) ** 2 * 1.5
    return cumulative_cov(np.zeros((robot.n_units, 2, 2)), var)


def estimate_press(
    spec: SweepSpec, lab: LabCalibration | None, rd: Readings
) -> tuple[ContactEstimate, float]:
    """Run the estimator over the readings; (its estimate at the end, effective std N)."""
    robot = spec.robot
    q = rd.q[-1]
    T_std = tension_std(spec, lab, q)
    scalar = float(T_std.max())
    cfg = EstimatorConfig(
        tension_noise_N=spec.estimator_noise_N if PER_SAMPLE_STD else scalar,
        false_alarm=spec.estimator_false_alarm,
    )
    obs: ObservationModel | None = _shared(spec, "obs")
    calibration, friction = None, None
    if spec.estimator_baseline == "calibrated":
        assert lab is not None and lab.calibration is not None
        calibration = lab.calibration.baseline(robot)
        friction = lab.calibration.friction_compensation()
        if friction is not None:
            friction = replace(friction, stick_policy=spec.estimator_stick_policy)
    est = ContactEstimator(
        robot, cfg, obs, spec.estimator_baseline, calibration, friction, **_MODEL_KW
    )
    first = 0
    if spec.estimator_baseline == "tare":
        est.tare(rd.tare_N)
        first = rd.first_hold  # the tare is taken at q: the approach is before it
    comp = None if friction is None else FrictionState(robot, friction)
    cum: CumulativeTest | None = None
    if spec.estimator_test == "cumulative":
        cum = CumulativeTest(cfg, _cumulative_cov(spec, lab, q, T_std))
    T_last = rd.tensions_N[-1]
    extra_last: FloatArray | None = None  # the last sample's stick covariance (N, 2, 2)
    e: ContactEstimate | None = None
    unit = 0
    for k in range(first, rd.q.shape[0]):
        t_s = 1e-3 * (k - rd.first_hold)
        if PER_SAMPLE_STD:
            e = est.update(rd.q[k], rd.tensions_N[k], t_s, tension_std_N=T_std)
        else:
            e = est.update(rd.q[k], rd.tensions_N[k], t_s)
        c_k = None
        if comp is not None and (k <= rd.first_hold or cum is not None):
            # q is held from the first hold sample on, so the directions no longer change
            c_k = comp.step(rd.q[k], rd.tensions_N[k])
        if cum is not None and e.valid:
            unit = cum.update(e.dM, None if c_k is None else c_k.extra_cov_Nm2)
    assert e is not None
    if comp is not None:
        c_last = comp.step(q, T_last)
        T_last, extra_last = c_last.tensions_N, c_last.extra_cov_Nm2  # the end tensions
    if cum is not None:
        std_cum = dM_noise_std(robot, spec.estimator_noise_N)
        e = _estimate_for_unit(spec, e, unit, q, std_cum, _whitening(std_cum, extra_last))
    rod = _shared(spec, "rod")
    if rod is not None:
        from cathsense.estimation.rod_solve import refine_estimate

        if PER_SAMPLE_STD:
            dM_std = robot.hole_radii * T_std[:, 0] * math.sqrt(1.5)
        else:
            dM_std = dM_noise_std(robot, scalar)
        e = refine_estimate(rod, e, q, T_last, dM_std, _whitening(dM_std, extra_last))
    return e, scalar


def _whitening(dM_std: FloatArray, extra_cov: FloatArray | None) -> FloatArray | None:
    """ΔM's whitening (N, 2, 2) for the solves: the isotropic std (N,) plus a stuck cable's
    covariance (N, 2, 2), as the estimator weighs its own solves; None without one."""
    if extra_cov is None or not np.any(extra_cov):
        return None
    return weights(isotropic_cov(np.asarray(dM_std) ** 2) + extra_cov).whiten
