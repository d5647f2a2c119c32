"""The contact hypotheses on the rod model, tracked from sample to sample.

:mod:`.rod_solve` re-solves one sample from scratch (Levenberg–Marquardt over full rod
solves: tens of ms). Here each hypothesis keeps its rod state z (strains and the cables'
moments) and load parameters x from the last sample, and takes Gauss–Newton steps on
the observation misfit with the rod's equilibrium as the constraint
(:mod:`._track_kernels`), reusing the inverse Jacobian across samples and refreshing it
when it goes stale: when a step stops contracting the rod residual, when q or the load
moved far from where it was built, or after ``max_age`` samples.

- ``converge=False`` (the 1 kHz loop): up to two steps per sample.
- ``converge=True`` (offline logs, ``reproduce``): steps until the step is below 1e-10 of
  the unknowns' scale, then, unless the Jacobian was built where the sample converged, a
  refresh and more steps, so the result is the rod model's least-squares solution.

A contact's first sample starts from the linear (constant-curvature) estimate and the
free shape. A hypothesis that fails (no equilibrium, outside the model's range) is
reported as failed; the estimator then publishes the linear values and says so.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cathsense.errors import CathsenseError
from cathsense.estimation import _track_kernels as tk
from cathsense.estimation.rod_model import HOLDS, RodModel
from cathsense.kinematics import arc_points
from cathsense.util.types import FloatArray

KIND_MOMENT = tk.KIND_MOMENT
KIND_FORCE = tk.KIND_FORCE


@dataclass(frozen=True)
class _Cut:
    """Where a hypothesis' load cuts the mesh (a PointLoadLike without a load)."""

    unit: int
    sigma: float
    force: FloatArray = field(default_factory=lambda: np.zeros(3))
    moment: FloatArray = field(default_factory=lambda: np.zeros(3))


@dataclass
class RodSample:
    """What every hypothesis needs of one sample: q (N, 2), its constant-curvature frames
    (N + 1, 4, 4) and uv (N, 2), the held curvature b (N, 2), the cables' torsional
    stiffening τ (N,), and the rod's free moments M_free (N, 2)."""

    q: FloatArray
    frames: FloatArray
    uv: FloatArray
    b: FloatArray
    tau: FloatArray
    free: FloatArray


@dataclass(frozen=True)
class RodFit:
    """One hypothesis at one sample: torque_base (3,) (the moment, or the force's torque
    about o_(c−1)), force_base (3,) (zeros for a moment), sigma (1.0 for a moment) and its
    std, chi2 (the weighted misfit Σ over units 1…c), steps taken, refreshed (the Jacobian
    was rebuilt for this sample)."""

    torque_base: FloatArray
    force_base: FloatArray
    x: FloatArray
    sigma: float
    sigma_std: float
    chi2: float
    steps: int
    refreshed: bool


class RodHypothesisError(CathsenseError, RuntimeError):
    """The rod model found no solution of the hypothesis for this sample."""


ONSET = "onset"  # a hypothesis whose first Jacobian the worker is still building


class TrackedHypothesis:
    """A pure moment (``KIND_MOMENT``) or a normal point force (``KIND_FORCE``) on unit c
    (0-based), tracked on ``model``."""

    # the load's relative change that makes a Jacobian stale: none while tracking (S is
    # kept current, and a slow contraction flags the LU); offline, CONVERGE_DRIFT
    drift = math.inf

    def __init__(self, model: RodModel, kind: int, c: int, max_age: int = 1000) -> None:
        robot = model.robot
        self.model, self.kind, self.c, self.max_age = model, kind, c, max_age
        self.n_el = model.n
        mesh = model._mesh([_Cut(c, 1.0 if kind == KIND_MOMENT else 0.5)])
        self.el_unit, self.unit_first, self.ld_node = mesh.el_unit, mesh.unit_first, mesh.ld_node
        self.el_h = mesh.el_h.copy()
        ne = self.el_h.size
        N = robot.n_units
        L = robot.lengths
        self.L = np.ascontiguousarray(L, dtype=float)
        self.K = np.ascontiguousarray(model._K)
        self.hold = HOLDS[model.hold]
        self.zscale = np.concatenate(
            [np.repeat(1.0 / L[self.el_unit], 3), np.repeat(self.K[:, 0] / L, 2)]
        )
        self.n = 3 * ne + 2 * N
        self.p = 2 if kind == KIND_MOMENT else 3
        self.z = np.zeros(self.n)
        self.x = np.zeros(self.p)
        self.LU = np.empty((self.n, self.n))
        self.piv = np.zeros(self.n, dtype=np.int64)
        self.S = np.empty((self.n, self.p))
        self.started = False
        self.have_J = False
        self.stale = False
        self._q_J = np.zeros((N, 2))
        self._x_J = np.zeros(self.p)
        self._age = 0
        self._pending: tuple[Future[Any], FloatArray, FloatArray] | None = None
        self._last_fit: RodFit | None = None
        # over the run: Jacobians built, and ticks whose steps were redone on one built in
        # the tick (shared by a tracker's hypotheses)
        self.stats = {"refreshes": 0, "rescues": 0}
        self._torque = np.zeros(3)
        self._force = np.zeros(3)
        self._info = np.zeros(8)

    def start(self, x0: FloatArray, sample: RodSample) -> None:
        """Start from load parameters x0 (p,) and the free shape of ``sample``."""
        ne = self.el_h.size
        L = self.L
        u = np.zeros((ne, 3))
        u[:, :2] = (sample.b / L[:, None])[self.el_unit]
        lam = self.K[:, :1] * sample.b / L[:, None]
        self.z = np.concatenate([u.ravel(), lam.ravel()])
        self.x = np.array(x0, dtype=float)
        if self.kind == KIND_FORCE:
            self.x[2] = min(max(self.x[2], tk.SIGMA_MIN), 1.0)
        self.started, self.have_J, self.stale = True, False, False
        self._last_fit = None

    def _xscale(self) -> FloatArray:
        x = self.x
        if self.kind == KIND_MOMENT:
            s = max(math.hypot(x[0], x[1]), 1e-5)
            return np.array([s, s])
        s = max(math.hypot(x[0], x[1]), 1e-3)
        return np.array([s, s, 1.0])

    def needs_refresh(self, q: FloatArray) -> bool:
        """No Jacobian, a stale one (its last step did not contract), or one built far
        from here: q moved by 30 mrad, the load by ``drift`` (relative), or ``max_age``
        samples ago. S is kept current apart from it, so these bound the rate of
        convergence, not the solution."""
        if not self.have_J or self.stale or self._age >= self.max_age:
            return True
        if float(np.max(np.abs(q - self._q_J))) > 0.03:
            return True
        return float(np.max(np.abs(self.x - self._x_J) / self._xscale())) > self.drift

    def _build(
        self, z: FloatArray, x: FloatArray, el_h: FloatArray, s: RodSample
    ) -> tuple[FloatArray, NDArray[np.int64], FloatArray]:
        """A new factorisation (LU (n, n), pivots (n,)) and S (n, p) at (z, x); raises
        RodHypothesisError where it is not finite. Thread-safe on copies of z, x, el_h."""
        LU = np.empty((self.n, self.n))
        piv = np.zeros(self.n, dtype=np.int64)
        S = np.empty((self.n, self.p))
        xs = self._xscale()
        ok = tk.refresh(
            z, x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L, self.el_unit,
            el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node, self.hold,
            self.zscale, xs, LU, piv, S,
        )  # fmt: skip
        if not ok:
            raise RodHypothesisError("rod hypothesis: non-finite Jacobian")
        return LU, piv, S

    def _install(
        self, J: tuple[FloatArray, NDArray[np.int64], FloatArray], q: FloatArray, x: FloatArray
    ) -> None:
        self.LU, self.piv, self.S = J
        self.have_J, self.stale, self._age = True, False, 0
        self.stats["refreshes"] += 1
        self._q_J[:] = q
        self._x_J[:] = x

    def refresh(self, s: RodSample) -> None:
        """Rebuild the Jacobian here and now (a contact's onset, offline)."""
        self._pending = None
        self._install(self._build(self.z, self.x, self.el_h, s), s.q, self.x)

    def refresh_async(self, s: RodSample) -> None:
        """Rebuild the Jacobian at this state in the worker thread; the steps go on with
        the old one until :meth:`poll` installs the new."""
        if self._pending is not None:
            return
        z, x, el_h, q = self.z.copy(), self.x.copy(), self.el_h.copy(), s.q.copy()
        fut = _executor().submit(self._build, z, x, el_h, s)
        self._pending = (fut, q, x)

    def poll(self) -> None:
        """Install a finished background Jacobian (one that failed is dropped: the old
        one stays, marked stale so that another is built; without an old one, the
        RodHypothesisError is raised)."""
        if self._pending is None or not self._pending[0].done():
            return
        fut, q, x = self._pending
        self._pending = None
        try:
            self._install(fut.result(), q, x)
        except RodHypothesisError:
            if not self.have_J:
                raise  # the first Jacobian failed: the hypothesis falls back
            self.stale = True

    def refine_s(self, s: RodSample, n_iter: int) -> float:
        """Bring S to the current state on the cached LU (:func:`refine_sensitivity`)."""
        change = tk.refine_sensitivity(
            self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L, self.el_unit,
            self.el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node, self.hold, self.LU,
            self.piv, self.S, self._xscale(), n_iter,
        )  # fmt: skip
        if not math.isfinite(change):
            raise RodHypothesisError("rod hypothesis: non-finite sensitivity")
        return float(change)

    def steps(self, s: RodSample, dM: FloatArray, w: FloatArray, n_steps: int, tol: float) -> int:
        """Up to ``n_steps`` steps on this sample (dM (N, 2), weights w (N,)); the status."""
        status = tk.track(
            self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L, self.el_unit,
            self.el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node, self.hold, self.LU,
            self.piv, self.S, dM, w, s.free, self.zscale, self._xscale(), n_steps, tol,
            self._torque, self._force, self._info,
        )  # fmt: skip
        if status == tk.ST_FAIL:
            self.started = self.have_J = False
            raise RodHypothesisError("rod hypothesis: no solution in the model's range")
        self.stale = status == tk.ST_STALE
        return int(status)

    def fit(self, refreshed: bool) -> RodFit:
        sigma = 1.0 if self.kind == KIND_MOMENT else float(self.x[2])
        return RodFit(
            self._torque.copy(), self._force.copy(), self.x.copy(), sigma,
            float(self._info[4]), float(self._info[0]), int(self._info[5]), refreshed,
        )  # fmt: skip

    def track(
        self, s: RodSample, dM: FloatArray, w: FloatArray, refresh_ok: bool, background: bool
    ) -> RodFit | None:
        """The loop's step: a Jacobian refresh if needed (in the worker thread with
        ``background``, else here if ``refresh_ok``), S brought up to date every other
        tick, then one step. None while the first Jacobian is being built."""
        refreshed = False
        self.poll()
        if self.needs_refresh(s.q):
            if background:
                self.refresh_async(s)
            elif refresh_ok:
                self.refresh(s)
                refreshed = True
        if not self.have_J:
            if self._pending is not None:
                return None  # the first Jacobian is on its way
            raise RodHypothesisError("rod hypothesis: no Jacobian yet")
        self._age += 1
        z0, x0, S0 = self.z.copy(), self.x.copy(), self.S.copy()
        if self._age % 2 == 0:  # S drifts slowly: every other tick keeps it current
            self.refine_s(s, 1)
        self.steps(s, dM, w, 1, 1e-9)
        diverged = self._info[2] > 2.0 * self._info[7] + 1e-9
        jumped = float(np.max(np.abs(self.x - x0) / self._xscale())) > 0.2
        if (diverged or jumped) and not refreshed:
            # the old Jacobian sent the state away from equilibrium, or the load moved by a
            # fifth in one sample: undo the steps and take them again on a Jacobian built
            # here and now (rare: it bounds the error where the worker is late)
            self.z, self.x, self.S = z0, x0, S0
            self.refresh(s)
            self.stats["rescues"] += 1
            refreshed = True
            self.steps(s, dM, w, 2, 1e-9)
        self._last_fit = self.fit(refreshed)
        return self._last_fit

    def converge(self, s: RodSample, dM: FloatArray, w: FloatArray) -> RodFit:
        """Steps until the step is below 1e-10 of the unknowns' scale with S current at the
        solution (:meth:`refine_s`): the rod model's least-squares solution."""
        self._pending = None
        refreshed = False
        big = math.inf
        for _ in range(60):
            if self.needs_refresh(s.q):
                self.refresh(s)
                refreshed = True
            self._age += 1
            # far from the solution (a cold start): one step at a time, so that the
            # Jacobian follows the state (a Newton path, not a chord one that can wander to
            # another minimum); near it, chord steps in one call
            near = big < 1e-3
            change = self.refine_s(s, 3 if near else 1)
            self.steps(s, dM, w, 40 if near else 1, 1e-10)
            big = float(self._info[3])
            if big < 1e-10 and change < 1e-5:
                return self.fit(refreshed)
            if near and change > 1e-2:
                self.stale = True  # the sensitivity converges slowly on this LU: a new one
        raise RodHypothesisError("rod hypothesis: did not converge")


_EXECUTOR: ThreadPoolExecutor | None = None


def _forget_executor() -> None:
    global _EXECUTOR
    _EXECUTOR = None  # a forked child has the object but not its thread: start a new one


os.register_at_fork(after_in_child=_forget_executor)


def _executor() -> ThreadPoolExecutor:
    """The one worker thread that rebuilds Jacobians beside the loop (the kernel releases
    the GIL)."""
    global _EXECUTOR
    if _EXECUTOR is None:
        _EXECUTOR = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cathsense-rod")
    return _EXECUTOR


LinearFields = dict[str, Any]
# Offline, a Jacobian is rebuilt when the load moved by 30 % since it was built (S is
# brought to the solution on it, so its age only sets the rate): on bench_rod_track's
# press the torques are within 2e-4 (the moment hypothesis of a point force, which fits
# worst) and 1e-8 (the force's) of those with a Jacobian rebuilt at every 0.2 %.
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
    ) -> None:
        self.model, self.converge, self.solve_point = model, converge, solve_point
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

    def reset(self) -> None:
        self._c = -1
        self._hyps = []

    def sample(self, q: FloatArray, tensions: FloatArray, uv: FloatArray) -> RodSample:
        """The per-sample inputs of every hypothesis: q (N, 2), tensions (N, 3), uv (N, 2)."""
        N = q.shape[0]
        out = RodSample(
            q, np.empty((N + 1, 4, 4)), np.ascontiguousarray(uv), np.empty((N, 2)),
            np.empty(N), np.empty((N, 2)),
        )  # fmt: skip
        tk.sample_inputs(
            out.uv, tensions, self._L, self._r, self.model._K, out.frames, out.b, out.tau,
            out.free,
        )  # fmt: skip
        return out

    def _for_unit(self, c: int) -> list[TrackedHypothesis]:
        if c != self._c:
            self._c = c
            self._hyps = [TrackedHypothesis(self.model, KIND_MOMENT, c)]
            if c >= 1 and self.solve_point:
                self._hyps.append(TrackedHypothesis(self.model, KIND_FORCE, c))
            for h in self._hyps:
                h.stats = self.stats
                if self.converge:
                    h.drift = CONVERGE_DRIFT
            self._retry_at = [0, 0]
        return self._hyps

    def _x0(self, h: TrackedHypothesis, s: RodSample, lin: LinearFields) -> FloatArray | None:
        if h.kind == KIND_MOMENT:
            return np.asarray(lin["torque_local"], dtype=float) if "torque_local" in lin else None
        if not lin.get("observable"):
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
            if self.background:
                # contact onset: the first Jacobian in the worker, the linear values meanwhile
                h.refresh_async(s)
                return ONSET
            # contact onset: a few chord steps on a fresh Jacobian, then track
            h.refresh(s)
            h.steps(s, dM, w, 4, 1e-9)
            h._last_fit = h.fit(True)
            return h._last_fit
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
        "rod", "rod-onset-linear" (a hypothesis' first Jacobian is being built in the
        worker: its linear values stand in) or "rod-fallback-linear" (one failed)."""
        self._tick += 1
        hyps = self._for_unit(c)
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
                out["torque_local"] = fit.x.copy()
                out["torque_base"] = fit.torque_base
            else:
                out.update(
                    observable=True,
                    force_base=fit.force_base,
                    contact_s=fit.sigma,
                    contact_s_std=fit.sigma_std if math.isfinite(fit.sigma_std) else 1.0,
                    torque_origin_base=fit.torque_base,
                )
        status = "rod-fallback-linear" if fell_back else "rod-onset-linear" if onset else "rod"
        return out, status, best


_POINT_FIELDS = ("observable", "force_base", "contact_s", "contact_s_std", "torque_origin_base")
