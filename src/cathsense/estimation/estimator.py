"""The sensorless contact estimator: streaming (one sample, stateful) and batch APIs.

Per sample: ΔM_k = M_k(measured) − M_k(baseline) for every unit, its χ²
significance against the tension noise (configured, or given per sample), the
contacted unit (the most distal significant one, with hysteresis and debounce),
the article's contact torque (pure-moment hypothesis), and for c ≥ 2 the force,
point and true torque about o_(c−1) (point-force hypothesis). For c = 1 those are
flagged not observable.

``model="rod"`` (the default) solves the hypotheses on the rod model with torsion
(:mod:`.rod_track`: tracked from sample to sample, or converged per sample with
``converge=True``); the linear constant-curvature solve is then only its start at a
contact's onset and its fallback (``model_status`` says when). ``model="linear"``
solves them on the linear observation model alone.

Identification uses the same model: a load on unit c leaves the rod model's cables of
units > c exactly unchanged, torsion or not, so the ΔM test picks c; and a contact
that fades keeps its unit while the rod hypothesis on it still fits, instead of
passing to a proximal unit whose change outlasts the contacted unit's.

Invalid samples (non-finite, negative tension, β beyond its limit) are marked
invalid and the last valid estimate is held; no NaN is ever returned.

This module holds :class:`ContactEstimator` (the streaming state machine and its solves),
:func:`estimate_batch` and :func:`bind_observation`. The settings, the per-sample result
and the noise helpers live in :mod:`.estimate_types`, the batch result in :mod:`.batch`;
every one of those names is re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cathsense._kernels import kinematics as kk
from cathsense.estimation import _cc_kernels as ck
from cathsense.estimation import _step_kernels as sk
from cathsense.estimation.batch import BatchEstimate
from cathsense.estimation.cc_model import ConstantCurvatureObservation
from cathsense.estimation.dm_noise import STD_FLOOR_N, DMNoise, DMWeights, isotropic_weights
from cathsense.estimation.estimate_types import (
    MODEL_STATUSES,
    BaselineFn,
    BaselineMode,
    ContactEstimate,
    EstimatorConfig,
    EstimatorModel,
    check_sample,
    dM_noise_std,
    dM_noise_var,
    point_determined,
    streaming_estimate,
)
from cathsense.estimation.friction import FrictionCompensation, FrictionState
from cathsense.estimation.observation import LoadSensitivity, ObservationModel
from cathsense.estimation.rod_model import RodModel
from cathsense.estimation.rod_track import RodTracker
from cathsense.estimation.solve import solve_point_force, solve_pure_moment
from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel, driving_moments
from cathsense.statics.quasistatic import GL_NODES, GL_WEIGHTS, form_code
from cathsense.util.types import FloatArray

__all__ = [
    "MODEL_STATUSES",
    "BaselineFn",
    "BaselineMode",
    "BatchEstimate",
    "ContactEstimate",
    "ContactEstimator",
    "EstimatorConfig",
    "EstimatorModel",
    "bind_observation",
    "check_sample",
    "dM_noise_std",
    "dM_noise_var",
    "estimate_batch",
]

_EYE4 = np.eye(4)


class ContactEstimator:
    """Streaming estimator: call :meth:`update` once per sample.

    baseline: "model" (free-space quasi-static tensions at the current q),
    "tare" (moments recorded by :meth:`tare` at the same joint variables), or
    "calibrated" (a fitted function q → M given as ``calibration``).

    friction: capstan compensation of the motor-side tensions (see
    :mod:`cathsense.estimation.friction`); the pull direction comes from successive
    samples' q. Without it the compiled batch path is used unchanged.

    model: "rod" (the hypotheses on the rod model with torsion, tracked at the loop
    rate; ``observation`` is then the linear start and fallback) or "linear" (on
    ``observation`` alone, default cc-mean). Default: "rod", or "linear" where an
    ``observation`` is given (a caller naming a linear model gets that model).
    converge: with "rod", converge every sample fully instead of tracking (offline
    logs). rod_model: the rod model to use (default ``RodModel(robot)``: 8 elements per
    unit, cables held). rod_background: while tracking, build stale Jacobians over the
    ticks in bounded slices (no tick waits for a whole one; a contact's onset steps on
    the zero-load Jacobian meanwhile); False builds them in the tick.
    """

    def __init__(
        self,
        robot: Robot,
        config: EstimatorConfig | None = None,
        observation: ObservationModel | None = None,
        baseline: BaselineMode = "model",
        calibration: BaselineFn | None = None,
        friction: FrictionCompensation | None = None,
        model: EstimatorModel | None = None,
        converge: bool = False,
        rod_model: RodModel | None = None,
        rod_background: bool = True,
    ) -> None:
        if model is None:
            model = "rod" if observation is None else "linear"
        if model not in ("rod", "linear"):
            raise ValueError(f"model: expected 'rod' or 'linear', got {model!r}")
        self.robot = robot
        self.model: EstimatorModel = model
        self.config = config or EstimatorConfig()
        if observation is None:
            observation = ConstantCurvatureObservation(robot)
        self.observation: ObservationModel = observation
        if baseline not in ("model", "tare", "calibrated"):
            raise ValueError(f"baseline must be model, tare or calibrated, got {baseline!r}")
        if baseline == "calibrated" and calibration is None:
            raise ValueError("baseline 'calibrated' needs a calibration")
        self.baseline = baseline
        self._calibration = calibration
        self._model = QuasiStaticModel(robot)
        self._tare_M: FloatArray | None = None
        self._std = dM_noise_std(robot, self.config.tension_noise_N)
        # per unit: significant, confirmed (the hysteresis applies), samples below release,
        # samples above entry (rows _step_kernels.ROW_*)
        self._state = np.zeros((4, robot.n_units), dtype=np.int64)
        # constants of the compiled fast path
        self._beta_max = robot.beta_max
        self._r = robot.hole_radii
        self._phi = np.ascontiguousarray(robot.hole_angles)
        self._L = robot.lengths
        self._K_over_L = robot.bending_stiffness / robot.lengths
        self._inv_var = 1.0 / self._std**2
        self._w = 1.0 / self._std
        self._weights = isotropic_weights(self._std**2)  # ΔM's 2 × 2 weights (dm_noise)
        self._noise = DMNoise(robot)
        self._chi2_on = self.config.chi2_on
        self._chi2_off = self.config.chi2_on * self.config.release_ratio
        no_gravity = robot.gravity is None or robot.gravity.linear_density_kg_m == 0.0
        self._free_model = baseline == "model" and no_gravity
        self._no_baseline = np.zeros((robot.n_units, 2))
        self._q_shape, self._T_shape = (robot.n_units, 2), (robot.n_units, 3)
        self._uv = np.zeros((robot.n_units, 2))
        n = robot.n_units  # a per-sample std's weights (info, whiten, iso, cov), rewritten a tick
        self._std_weights = DMWeights(
            np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty(n), np.zeros((n, 2, 2))
        )
        self._consts = sk.robot_constants(self._beta_max, self._r, self._K_over_L, self._phi)
        self._settings = sk.settings(
            self._chi2_on, self._chi2_off, self.config.release_debounce,
            self.config.onset_streak, self._free_model,
        )  # fmt: skip
        obs = self.observation
        self._cc = obs if isinstance(obs, ConstantCurvatureObservation) else None
        self._form = form_code(obs.form) if isinstance(obs, ConstantCurvatureObservation) else 0
        self._reported = 0
        self._candidate = 0
        self._candidate_count = 0
        self._last: ContactEstimate | None = None
        self._friction = None if friction is None else FrictionState(robot, friction)
        self._rod: RodTracker | None = None
        self._fit_on = np.full(robot.n_units, np.inf)
        if model == "rod":
            rm = rod_model if rod_model is not None else RodModel(robot)
            self._rod = RodTracker(
                rm, converge, self.config.solve_point, background=rod_background,
                point_rel_std_max=self.config.point_rel_std_max,
            )  # fmt: skip
            # the rod hypothesis on unit c fits while its misfit χ² (2(c+1) − p dof, the
            # best of moment and force) stays below the false-alarm level: χ²'s inverse
            # survival function, 2·Q⁻¹(dof/2, α) (scipy.special: scipy.stats alone took
            # ~2 s of a CLI process's start)
            from scipy.special import gammainccinv

            for c in range(robot.n_units):
                p = 3 if c >= 1 and self.config.solve_point else 2
                dof = 2 * (c + 1) - p
                if dof > 0:
                    self._fit_on[c] = 2.0 * float(gammainccinv(0.5 * dof, self.config.false_alarm))
        self._status = "rod" if model == "rod" else "linear"

    # -- baselines ---------------------------------------------------------------------
    def tare(self, tensions: ArrayLike) -> None:
        """Record the contact-free baseline: tensions (N, 3) or (K, N, 3) averaged."""
        T = np.asarray(tensions, dtype=float)
        if T.ndim == 2:
            T = T[None]
        if T.shape[1:] != (self.robot.n_units, 3) or not np.all(np.isfinite(T)):
            raise ValueError(
                f"tare tensions must be finite with shape (K, {self.robot.n_units}, 3)"
            )
        self._tare_M = driving_moments(self.robot, T.mean(axis=0))

    def baseline_moments(self, q: FloatArray) -> FloatArray:
        """Baseline driving moments (N, 2) at joint variables q (N, 2)."""
        if self.baseline == "tare":
            if self._tare_M is None:
                raise ValueError("baseline 'tare' needs tare() before the first update")
            return self._tare_M
        if self.baseline == "calibrated":
            assert self._calibration is not None
            return self._calibration(q)
        return self._model.moments(q)

    def reset(self) -> None:
        """Forget every state: significance, reported unit, the held estimate, tracking."""
        self._state[:] = 0
        if self._rod is not None:
            self._rod.reset()
        self._reported = self._candidate = self._candidate_count = 0
        self._last = None
        if self._friction is not None:
            self._friction.reset()

    # -- per sample --------------------------------------------------------------------
    def update(
        self,
        q: ArrayLike,
        tensions: ArrayLike,
        t_s: float = 0.0,
        tension_std_N: ArrayLike | None = None,
    ) -> ContactEstimate:
        """One sample: joint variables q (N, 2) rad and cable tensions (N, 3) N.

        tension_std_N: this sample's per-cable tension std (N, 3) N (e.g. a drive
        observer's, inflated during motion); it replaces the configured noise in the χ²
        test and the solves' weights, as ΔM's full 2 × 2 covariance per unit
        (:mod:`.dm_noise`). A wrong shape raises ValueError; a non-finite or negative std
        makes the sample invalid (the last estimate is held).
        """
        qa = np.ascontiguousarray(q, dtype=float)
        T = np.ascontiguousarray(tensions, dtype=float)
        if qa.shape != self._q_shape or T.shape != self._T_shape:
            return self._hold(t_s)
        uncertain = False
        wts = self._weights  # the configured noise: the loop's path without a std or friction
        if tension_std_N is not None or self._friction is not None:
            T, wts, uncertain, ok = self._sample_noise(qa, T, tension_std_N)
            if not ok:
                return self._hold(t_s)
        use_model = self._free_model
        if use_model:
            base = self._no_baseline
        else:
            if ck.sample_status(qa, T, self._beta_max) != ck.STATUS_OK:
                return self._hold(t_s)
            base = np.ascontiguousarray(self.baseline_moments(qa), dtype=float)
        n = self._q_shape[0]
        dM, chi2, on = np.empty(self._q_shape), np.empty(n), np.empty(n, dtype=bool)
        uv = self._uv  # used within the tick only (the rod's sample keeps no reference)
        raw = sk.detect(
            qa, T, self._consts, self._settings, base, wts.info, self._state, uv, dM, chi2, on
        )
        if raw < 0:
            return self._hold(t_s)
        w = wts
        held: tuple[dict[str, Any], str, float] | None = None
        if self._rod is not None and 0 < raw < self._reported:
            # a fading contact: keep its unit while the rod hypothesis on it still fits
            held = self._rod_fields(self._reported - 1, dM, qa, uv, T, w)
            if held[2] <= self._fit_on[self._reported - 1]:
                raw = self._reported
        reported = self._reported
        if raw == reported:
            self._candidate_count = 0  # _debounce's first case, inline
        else:
            self._debounce(raw)
        extra: dict[str, Any] = {}
        status = self._status
        if self._reported:
            c = self._reported - 1
            if self._rod is None:
                extra = self._solve(c, dM, qa, uv, w)
            elif held is not None and self._reported == reported:
                extra, status = held[0], held[1]
            else:
                extra, status, _ = self._rod_fields(c, dM, qa, uv, T, w)
        elif self._rod is not None:
            self._rod.reset()
        est = streaming_estimate(t_s, dM, chi2, on, self._reported, extra, status, uncertain)
        self._last = est
        return est

    @property
    def defer_background(self) -> bool:
        """Off (default): :meth:`update` advances the rod's Jacobian builds, a slice a tick.
        On (the loop): the caller runs :meth:`background` after the tick's outputs, so the
        slice is off the torque-to-glove path."""
        return self._rod is not None and self._rod.defer

    @defer_background.setter
    def defer_background(self, on: bool) -> None:
        if self._rod is not None:
            self._rod.defer = bool(on) and not self._rod.converge

    def background(self) -> None:
        """With :attr:`defer_background`: a tick's slice of the Jacobian builds. Call it
        once per :meth:`update` (elsewhere it does nothing)."""
        if self._rod is not None and self._rod.defer:
            self._rod.advance_builds()

    def _sample_noise(
        self, qa: FloatArray, T: FloatArray, tension_std_N: ArrayLike | None
    ) -> tuple[FloatArray, DMWeights, bool, bool]:
        """A sample's tensions, ΔM weights, friction_uncertain and validity, with a
        per-sample tension std and/or friction compensation."""
        n = self.robot.n_units
        uncertain, sd, extra_cov = False, None, None
        if tension_std_N is not None:
            sd = np.ascontiguousarray(tension_std_N, dtype=float)
            if sd.shape != (n, 3):
                raise ValueError(f"tension_std_N: expected shape ({n}, 3), got {sd.shape}")
            if self._friction is None:
                # the loop's path: checked, and its weights, in one compiled call (into the
                # estimator's buffers: the weights serve this tick only)
                w = self._std_weights
                bad = sk.std_weights(
                    sd, self._r, self._phi, STD_FLOOR_N, w.cov, w.info, w.whiten, w.iso
                )
                if bad == sk.BAD_STD:
                    return T, self._weights, False, False
                if bad >= 0:
                    raise ValueError(f"dM covariance of unit {bad + 1} is not positive definite")
                return T, w, False, True
            if not (np.all(np.isfinite(sd)) and np.all(sd >= 0)):
                return T, self._weights, False, False
        if self._friction is not None:
            if ck.sample_status(qa, T, self._beta_max) != ck.STATUS_OK:
                return T, self._weights, False, False
            comp = self._friction.step(qa, T)
            T, uncertain = comp.tensions_N, comp.sticking
            # a sticking cable's end tension is an interval: ΔM's noise widened by its
            # half-width (unit policy: on both components; cable policy: along the cable)
            extra_cov = comp.extra_cov_Nm2
        return T, self._noise.sample_weights(self._weights, sd, extra_cov), uncertain, True

    def _rod_fields(
        self, c: int, dM: FloatArray, q: FloatArray, uv: FloatArray, T: FloatArray, w: DMWeights
    ) -> tuple[dict[str, Any], str, float]:
        """The rod model's estimate fields for a contact on unit c (0-based), its status and
        the best hypothesis' misfit χ²; linear values where a hypothesis failed. The rod
        takes one weight per unit (w.iso, conservative where ΔM's noise is anisotropic)."""
        assert self._rod is not None
        cache: list[dict[str, Any]] = []

        def linear() -> dict[str, Any]:
            if not cache:
                cache.append(self._solve(c, dM, q, uv, w))
            return cache[0]

        sample = self._rod.sample(q, T, uv)
        return self._rod.estimate(c, sample, dM, w.iso, linear)

    def _debounce(self, raw: int) -> None:
        if raw == self._reported:
            self._candidate_count = 0
            return
        if raw == self._candidate:
            self._candidate_count += 1
        else:
            self._candidate, self._candidate_count = raw, 1
        cfg = self.config
        need = cfg.handover_debounce if 0 < raw < self._reported else cfg.debounce
        if self._candidate_count >= need:
            self._reported, self._candidate_count = raw, 0

    def _hold(self, t_s: float) -> ContactEstimate:
        n = self.robot.n_units
        if self._last is None:
            return ContactEstimate(
                t_s, False, np.zeros((n, 2)), np.zeros(n), np.zeros(n, dtype=bool)
            )
        return replace(self._last, t_s=t_s, valid=False)

    def _batch_compiled(self, t: FloatArray, q: FloatArray, T: FloatArray) -> BatchEstimate:
        n_t, n = q.shape[0], self.robot.n_units
        if self._free_model:
            base = np.zeros((n_t, n, 2))
        else:
            base = np.zeros((n_t, n, 2))
            for k in range(n_t):
                if ck.sample_status(q[k], T[k], self._beta_max) == ck.STATUS_OK:
                    base[k] = self.baseline_moments(q[k])
        valid, unit, dM, t_loc, t_base, obs, force, sig, sig_std, t_orig = ck.batch(
            q, T, self._beta_max, self._r, self._phi, self._L, self._K_over_L, base,
            self._free_model, np.repeat(self._weights.info[None], n_t, axis=0),
            np.repeat(self._weights.whiten[None], n_t, axis=0), self._chi2_on, self._chi2_off,
            self.config.debounce, self.config.handover_debounce, self.config.release_debounce,
            self._form, GL_NODES,
            GL_WEIGHTS, self.config.solve_point,
            _EYE4,
        )  # fmt: skip
        obs = obs & (sig_std <= self.config.point_rel_std_max * sig)  # point_determined
        return BatchEstimate(
            t.copy(), valid, unit, dM, t_loc, t_base, obs, force, sig, sig_std, t_orig,
            model_status=np.full(n_t, "linear"),
        )  # fmt: skip

    def _solve(
        self, c: int, dM: FloatArray, q: FloatArray, uv: FloatArray, w: DMWeights
    ) -> dict[str, Any]:
        """Linear estimate fields for contact on unit c (0-based), ΔM weights w; {} when
        unsolvable."""
        point = c >= 1 and self.config.solve_point
        if self._cc is not None and not point:
            # the 1 kHz path: one compiled call for frames and the pure-moment solve
            n_loc, n_base, ok = ck.moment_from_q(
                uv, self._L, c, dM[c], self._form, GL_NODES, GL_WEIGHTS
            )
            return {"torque_local": n_loc, "torque_base": n_base} if ok else {}
        frames = kk.forward_q(q[None], self._L, _EYE4)[0]
        if self._cc is not None:
            n_loc, n_base, ok = ck.moment_solve(
                frames, uv, self._L, c, dM[c], self._form, GL_NODES, GL_WEIGHTS
            )
            if not ok:
                return {}
            out: dict[str, Any] = {"torque_local": n_loc, "torque_base": n_base}
            force, sigma, sigma_std, torque, _, _ = ck.point_solve(
                frames, uv, self._L, c, dM, w.whiten, self._form, GL_NODES, GL_WEIGHTS, 10, 30
            )
        else:
            sens = _sens_fn(self.observation, q, frames, uv)
            try:
                moment = solve_pure_moment(sens, frames, dM, c)
            except np.linalg.LinAlgError:
                return {}
            out = {"torque_local": moment.torque_local, "torque_base": moment.torque_base}
            if not point:
                return out
            sol = solve_point_force(sens, frames, uv, self._L, dM, c, 1.0 / w.iso, whiten=w.whiten)
            force, sigma, sigma_std, torque = (
                sol.force_base,
                sol.sigma,
                sol.sigma_std,
                sol.torque_origin_base,
            )
        if np.all(np.isfinite(force)) and np.all(np.isfinite(torque)) and math.isfinite(sigma):
            s_std = sigma_std if math.isfinite(sigma_std) else 1.0
            out.update(
                observable=point_determined(sigma, s_std, self.config.point_rel_std_max),
                force_base=force,
                contact_s=sigma,
                contact_s_std=s_std,
                torque_origin_base=torque,
            )
        return out


def bind_observation(
    robot: Robot, model: ObservationModel, q: FloatArray
) -> tuple[FloatArray, FloatArray, Callable[[int, float], LoadSensitivity]]:
    """Frames (N + 1, 4, 4), uv (N, 2) and sens(unit, sigma) of ``model`` at q (N, 2)."""
    qa = np.ascontiguousarray(q, dtype=float)
    frames = kk.forward_q(qa[None], robot.lengths, _EYE4)[0]
    uv = np.stack([qa[:, 1] * np.cos(qa[:, 0]), qa[:, 1] * np.sin(qa[:, 0])], axis=-1)
    return frames, uv, _sens_fn(model, qa, frames, uv)


def _sens_fn(
    model: ObservationModel, q: FloatArray, frames: FloatArray, uv: FloatArray
) -> Callable[[int, float], LoadSensitivity]:
    if isinstance(model, ConstantCurvatureObservation):
        return lambda unit, sigma: model.sensitivity_frames(frames, uv, unit, sigma)
    return lambda unit, sigma: model.sensitivity(q, unit, sigma)


def estimate_batch(
    estimator: ContactEstimator, t_s: ArrayLike, q: ArrayLike, tensions: ArrayLike
) -> BatchEstimate:
    """Run ``estimator`` over a log: t_s (T,), q (T, N, 2), tensions (T, N, 3).

    With ``model="linear"`` and the constant-curvature observation model the whole log
    runs in one compiled loop (same state machine as :meth:`ContactEstimator.update`);
    the rod model, other observation models, and an estimator that has already seen
    samples, go sample by sample through the streaming API (which keeps its state).
    """
    t = np.asarray(t_s, dtype=float)
    qa = np.ascontiguousarray(q, dtype=float)
    T = np.ascontiguousarray(tensions, dtype=float)
    n_t, n = t.shape[0], estimator.robot.n_units
    if qa.shape != (n_t, n, 2) or T.shape != (n_t, n, 3):
        raise ValueError(
            f"estimate_batch: expected q ({n_t}, {n}, 2) and tensions ({n_t}, {n}, 3), "
            f"got {qa.shape} and {T.shape}"
        )
    fresh = estimator._reported == 0 and estimator._last is None
    linear = estimator._rod is None
    plain = estimator._friction is None and estimator.config.onset_streak == 1
    if linear and estimator._cc is not None and fresh and plain:
        return estimator._batch_compiled(t, qa, T)
    return _batch_streaming(estimator, t, qa, T)


def _batch_streaming(
    estimator: ContactEstimator, t: FloatArray, qa: FloatArray, T: FloatArray
) -> BatchEstimate:
    estimates = [estimator.update(qa[k], T[k], float(t[k])) for k in range(t.shape[0])]
    return BatchEstimate.from_estimates(
        estimates, estimator.robot.n_units, estimator._friction is not None
    )
