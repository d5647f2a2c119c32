"""The contact hypotheses on the rod model, tracked from sample to sample.

:mod:`.rod_solve` re-solves one sample from scratch (Levenberg–Marquardt over full rod
solves: tens of ms). Here each hypothesis keeps its rod state z (strains and the cables'
moments) and load parameters x from the last sample, and takes Gauss–Newton steps on
the observation misfit with the rod's equilibrium as the constraint
(:mod:`._track_kernels`), reusing the inverse Jacobian across samples and refreshing it
when it goes stale: when a step stops contracting the rod residual, when q or the load
moved far from where it was built, or after ``max_age`` samples.

- ``converge=False`` (the 1 kHz loop): one step per sample. With ``background`` (the
  default) a stale Jacobian is rebuilt over the ticks, ``BUILD_BUDGET`` residuals a tick
  (:mod:`._track_build`), and a contact's onset steps on the residual's zero-load
  Jacobian until the full one is installed: no tick builds a whole Jacobian except to
  redo a step that diverged; without, it is rebuilt in the tick.
- ``converge=True`` (offline logs, ``reproduce``): steps until the step is below 1e-10 of
  the unknowns' scale with S current at the solution (one compiled call per sample and
  hypothesis, from the last sample's solution), so the result is the rod model's
  least-squares solution.

A contact's first sample starts from the linear (constant-curvature) estimate and the
free shape. A hypothesis that fails (no equilibrium, outside the model's range) is
reported as failed; the estimator then publishes the linear values and says so.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cathsense.estimation import _track_kernels as tk
from cathsense.estimation.estimate_types import point_determined
from cathsense.estimation.rod_hypothesis import (
    KIND_FORCE,
    KIND_MOMENT,
    ONSET,
    RodFit,
    RodHypothesisError,
    RodSample,
    TrackedHypothesis,
)
from cathsense.estimation.rod_model import RodModel
from cathsense.kinematics import arc_points
from cathsense.util.types import FloatArray

LinearFields = dict[str, Any]
# Offline, a Jacobian is rebuilt when the load moved by 30 % since it was built (S is
# brought to the solution on it, so its age only sets the rate): on bench_rod_track's
# presses the torques are within 4e-6 (the moment hypothesis of a point force, which fits
# worst) and 2e-6 (the force's) of those with a Jacobian rebuilt at every 0.2 %.
CONVERGE_DRIFT = 0.3


class RodTracker:
    """The contact hypotheses of the contacted unit, on ``model``, sample after sample.

    :meth:`estimate` returns the estimate's fields (as :class:`ContactEstimate` names
    them) with the rod model's values, each hypothesis that failed replaced by the
    linear one, and whether any failed. A failed hypothesis is retried from the linear
    estimate ``retry_after`` samples later (bounding what a failing load costs per tick).
    """

    def __init__(
        self,
        model: RodModel,
        converge: bool,
        solve_point: bool,
        retry_after: int = 20,
        background: bool = True,
        point_rel_std_max: float = 0.1,
    ) -> None:
        self.model, self.converge, self.solve_point = model, converge, solve_point
        self.point_rel_std_max = point_rel_std_max  # EstimatorConfig's: ``observable``
        self.background = background
        self._L = np.ascontiguousarray(model.robot.lengths, dtype=float)
        self._r = np.ascontiguousarray(model.robot.hole_radii, dtype=float)
        self.retry_after = retry_after
        self._c = -1
        self._hyps: list[TrackedHypothesis] = []
        self._retry_at = [0, 0]
        self._tick = 0
        self.failures = 0  # hypotheses that failed (fallback to linear), over the run
        self.stats = {"refreshes": 0, "rescues": 0}
        self._by_unit = {c: self._make(c) for c in range(model.robot.n_units)}
        N = model.robot.n_units
        self._K = np.ascontiguousarray(model._K)
        self._sample = RodSample(
            np.zeros((N, 2)), np.empty((N + 1, 4, 4)), np.zeros((N, 2)), np.empty((N, 2)),
            np.empty(N), np.empty((N, 2)),
        )  # fmt: skip

    def reset(self) -> None:
        self._c = -1
        self._hyps = []

    @property
    def defer(self) -> bool:
        """The Jacobian builds' slices run in :meth:`advance_builds`, not in the tick."""
        return any(h.defer for hyps in self._by_unit.values() for h in hyps)

    @defer.setter
    def defer(self, on: bool) -> None:
        for hyps in self._by_unit.values():
            for h in hyps:
                h.defer = on

    def advance_builds(self) -> None:
        """A tick's slice of the contacted unit's Jacobian builds (with ``defer``); a
        build that fails without a Jacobian to fall back on fails its hypothesis, which is
        retried from the linear estimate as in :meth:`estimate`."""
        for k, h in enumerate(self._hyps):
            try:
                h.advance_deferred(self._sample)
            except RodHypothesisError:
                h.started = False
                self._retry_at[k] = self._tick + self.retry_after
                self.failures += 1

    def sample(self, q: FloatArray, tensions: FloatArray, uv: FloatArray) -> RodSample:
        """The per-sample inputs of every hypothesis: q (N, 2), tensions (N, 3), uv (N, 2).

        The sample's arrays are the tracker's buffers, rewritten by the next call: a
        hypothesis copies what it keeps (the build's base point, q_J)."""
        out = self._sample
        out.q, out.uv = q, np.ascontiguousarray(uv)
        tk.sample_inputs(
            out.uv, tensions, self._L, self._r, self._K, out.frames, out.b, out.tau, out.free
        )
        return out

    def _make(self, c: int) -> list[TrackedHypothesis]:
        hyps = [TrackedHypothesis(self.model, KIND_MOMENT, c)]
        if c >= 1 and self.solve_point:
            hyps.append(TrackedHypothesis(self.model, KIND_FORCE, c))
        for h in hyps:
            h.stats = self.stats
            if self.converge:
                h.drift = CONVERGE_DRIFT
        return hyps

    def _for_unit(self, c: int) -> list[TrackedHypothesis]:
        """Unit c's hypotheses (made with the tracker, so that a contact's onset does not
        pay for their meshes and buffers), not started on a change of unit."""
        if c != self._c:
            self._c = c
            self._hyps = self._by_unit[c]
            for h in self._hyps:
                h.started = False
            self._retry_at = [0, 0]
        return self._hyps

    def _x0(self, h: TrackedHypothesis, s: RodSample, lin: LinearFields) -> FloatArray | None:
        if h.kind == KIND_MOMENT:
            return np.asarray(lin["torque_local"], dtype=float) if "torque_local" in lin else None
        if lin.get("force_base") is None:  # a start where the linear solve has one
            return None
        sigma = min(max(float(lin["contact_s"]), tk.SIGMA_MIN), 1.0)
        E = arc_points(self.model.robot, s.q, h.c, [sigma], frames=s.frames)[0, :3, :2]
        return np.array([*(E.T @ np.asarray(lin["force_base"], dtype=float)), sigma])

    def _solve(
        self,
        k: int,
        h: TrackedHypothesis,
        s: RodSample,
        dM: FloatArray,
        w: FloatArray,
        linear: Callable[[], LinearFields],
        refresh_ok: bool,
    ) -> RodFit | str | None:
        """The hypothesis' fit, ONSET (the linear values stand in until its first Jacobian
        is built) or None (failed)."""
        try:
            if h.started and self.converge:
                try:
                    return h.converge(s, dM, w)
                except RodHypothesisError:
                    h.started = False  # from the linear estimate once more
            if h.started:
                fit = h.track(s, dM, w, refresh_ok, self.background)
                return ONSET if fit is None else fit
            if self._tick < self._retry_at[k]:
                return None
            x0 = self._x0(h, s, linear())
            if x0 is None:
                raise RodHypothesisError("rod hypothesis: no linear start")
            h.start(x0, s)
            if self.converge:
                return h.converge(s, dM, w)
            fit = h.first_steps(s, dM, w, self.background)
            return ONSET if fit is None else fit
        except (RodHypothesisError, np.linalg.LinAlgError):
            h.started = False
            self._retry_at[k] = self._tick + self.retry_after
            self.failures += 1
            return None

    def estimate(
        self,
        c: int,
        s: RodSample,
        dM: FloatArray,
        w: FloatArray,
        linear: Callable[[], LinearFields],
    ) -> tuple[LinearFields, str, float]:
        """(fields, status, χ² of the best-fitting hypothesis) for a contact on unit c
        (0-based). dM (N, 2); w (N,) ΔM's inverse noise std; ``linear()`` the linear
        estimate's fields (called only where needed: a start or a fallback). status:
        "rod", "rod-onset-linear" (a hypothesis has no Jacobian that contracts yet, its
        full one being built over ticks: its linear values stand in) or
        "rod-fallback-linear" (one failed)."""
        self._tick += 1
        hyps = self._hyps if c == self._c else self._for_unit(c)
        out: LinearFields = {}
        fell_back = onset = False
        best = math.inf
        refresh_ok = True
        for k, h in enumerate(hyps):
            fit = self._solve(k, h, s, dM, w, linear, refresh_ok)
            if isinstance(fit, RodFit) and fit.refreshed:
                refresh_ok = False  # one Jacobian rebuilt per tick: bounds the tick's time
            if not isinstance(fit, RodFit):
                fell_back |= fit is None
                onset |= fit == ONSET
                lin = linear()
                if h.kind == KIND_MOMENT:
                    for key in ("torque_local", "torque_base"):
                        if key in lin:
                            out[key] = lin[key]
                else:
                    for key in _POINT_FIELDS:
                        if key in lin:
                            out[key] = lin[key]
                continue
            best = min(best, fit.chi2)
            if h.kind == KIND_MOMENT:
                # the fit's own arrays (copies of the hypothesis' state, never written)
                out["torque_local"] = fit.x
                out["torque_base"] = fit.torque_base
            else:
                s_std = fit.sigma_std if math.isfinite(fit.sigma_std) else 1.0
                out.update(
                    observable=point_determined(fit.sigma, s_std, self.point_rel_std_max),
                    force_base=fit.force_base,
                    contact_s=fit.sigma,
                    contact_s_std=s_std,
                    torque_origin_base=fit.torque_base,
                )
        status = "rod-fallback-linear" if fell_back else "rod-onset-linear" if onset else "rod"
        return out, status, best


_POINT_FIELDS = ("observable", "force_base", "contact_s", "contact_s_std", "torque_origin_base")
