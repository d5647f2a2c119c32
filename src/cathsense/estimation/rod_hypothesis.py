"""One contact hypothesis on the rod model, tracked from sample to sample
(:mod:`.rod_track`): its state, its Jacobian (built in the tick, over ticks in bounded
slices, or at a contact's onset at zero load) and its steps (:mod:`._track_kernels`,
:mod:`._track_build`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cathsense.errors import CathsenseError
from cathsense.estimation import _track_build as tb
from cathsense.estimation import _track_kernels as tk
from cathsense.estimation.rod_model import HOLDS, RodModel
from cathsense.util.frozen import fill_frozen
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


ONSET = "onset"  # a hypothesis without a Jacobian to step on yet: its linear values stand in

# while tracking, a Jacobian is built over ticks, BUILD_BUDGET residual evaluations a tick
# (≈ 100–150 for a whole one); a build starts when a step contracted R by less than
# SLOW_CONTRACTION, early enough that it is ready before the chord stalls (4×)
BUILD_BUDGET = 8.0
SLOW_CONTRACTION = 0.1
REFINE_EVERY = 4


class TrackedHypothesis:
    """A pure moment (``KIND_MOMENT``) or a normal point force (``KIND_FORCE``) on unit c
    (0-based), tracked on ``model``."""

    # the load's relative change that makes a Jacobian stale: none while tracking (S is
    # kept current, and a slow contraction flags the LU); offline, CONVERGE_DRIFT
    drift = math.inf
    # the build's slices run in :meth:`advance_deferred` (the loop calls it once a tick's
    # outputs are out), not in :meth:`track`
    defer = False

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
        n = self.n = 3 * ne + 2 * N
        p = self.p = 2 if kind == KIND_MOMENT else 3
        self.z = np.zeros(n)
        self.x = np.zeros(p)
        self.LU = np.empty((n, n))
        self.piv = np.zeros(n, dtype=np.int64)
        self.S = np.empty((n, p))
        self.started = False
        self.have_J = False
        self.approx = False  # the LU is the onset's zero-load Jacobian
        self.stale = False
        self.slow = False  # the last step contracted R by less than SLOW_CONTRACTION
        self._q_J = np.zeros((N, 2))
        self._x_J = np.zeros(p)
        self._age = 0
        self._last_fit: RodFit | None = None
        self._installed = False  # advance_deferred() installed a Jacobian since the last tick
        self._refine_due = False  # advance_deferred() is to bring S to the state
        # the Jacobian being built over ticks: its base point and buffers (_track_build)
        self._b = _BuildBuffers(n, p, ne, N)
        self._xs = np.ones(p)
        self._st = np.zeros(4, dtype=np.int64)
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
        self.started, self.have_J, self.stale, self.approx = True, False, False, False
        self._b.prog[0] = tb.PH_IDLE
        self._last_fit = None

    def _xscale(self) -> FloatArray:
        tb.xscale_of(self.kind, self.x, self._xs)
        return self._xs

    def needs_refresh(self, q: FloatArray) -> bool:
        """No Jacobian, a stale one (its last step did not contract), or one built far
        from here: q moved by 30 mrad, the load by ``drift`` (relative), or ``max_age``
        samples ago. S is kept current apart from it, so these bound the rate of
        convergence, not the solution."""
        if not self.have_J or self.stale or self._age >= self.max_age:
            return True
        return bool(tb.moved(q, self._q_J, self.x, self._x_J, self.kind, self.drift))

    def _build(
        self, z: FloatArray, x: FloatArray, el_h: FloatArray, s: RodSample
    ) -> tuple[FloatArray, NDArray[np.int64], FloatArray]:
        """A new factorisation (LU (n, n), pivots (n,)) and S (n, p) at (z, x); raises
        RodHypothesisError where it is not finite."""
        LU = np.empty((self.n, self.n))
        piv = np.zeros(self.n, dtype=np.int64)
        S = np.empty((self.n, self.p))
        xs = self._xscale()
        ok = tb.refresh(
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
        self.have_J, self.stale, self.slow, self.approx, self._age = True, False, False, False, 0
        self.stats["refreshes"] += 1
        self._q_J[:] = q
        self._x_J[:] = x

    def refresh(self, s: RodSample) -> None:
        """Rebuild the Jacobian here and now (a contact's onset, offline, a rescue)."""
        self._b.prog[0] = tb.PH_IDLE
        self._install(self._build(self.z, self.x, self.el_h, s), s.q, self.x)

    @property
    def building(self) -> bool:
        """A Jacobian is being built over ticks."""
        return bool(self._b.prog[0] != tb.PH_IDLE)

    def begin_build(self, s: RodSample) -> None:
        """Start building a Jacobian at this state, ``BUILD_BUDGET`` residuals a tick
        (:meth:`advance_build`); the steps go on with the old one meanwhile."""
        b = self._b
        tb.build_start(
            self.z, self.x, self.el_h, s.frames, s.uv, s.b, s.tau, b.z, b.x, b.h, b.frames,
            b.uv, b.b, b.tau, b.prog,
        )  # fmt: skip
        b.q[:] = s.q
        b.xs[:] = self._xscale()

    def advance_build(self, budget: float) -> bool:
        """Advance the build by ``budget`` residual evaluations; True when it completed
        and was installed. A build that failed is dropped (the old Jacobian stays, marked
        stale so that another is built; without one, RodHypothesisError)."""
        b = self._b
        done = tb.build_slice(
            b.z, b.x, self.kind, self.c, self.n_el, b.frames, b.uv, self.L, self.el_unit, b.h,
            self.unit_first, self.K, b.tau, b.b, self.ld_node, self.hold, self.zscale, b.xs,
            b.J, b.Rx, b.r0, b.piv, b.S, b.prog, budget,
        )  # fmt: skip
        if done == 1:
            b.prog[0] = tb.PH_IDLE
            J = (b.J, b.piv, b.S)
            b.J, b.piv, b.S = self.LU, self.piv, self.S
            self._install(J, b.q, b.x)
            return True
        if done < 0:
            if not self.have_J:
                raise RodHypothesisError("rod hypothesis: non-finite Jacobian")
            self.stale = True
        return False

    def advance_deferred(self, s: RodSample) -> None:
        """With ``defer``, after the tick's outputs, on its sample s: S brought to the
        state where :meth:`track` left it due, and a slice of the Jacobian being built
        (``BUILD_BUDGET`` residuals); the next :meth:`track` steps on it once it is
        installed. Raises RodHypothesisError as :meth:`advance_build` (or where S is not
        finite)."""
        if self._refine_due:
            self._refine_due = False
            if self.started and self.have_J:
                change = tk.refine_sensitivity(
                    self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L,
                    self.el_unit, self.el_h, self.unit_first, self.K, s.tau, s.b,
                    self.ld_node, self.hold, self.LU, self.piv, self.S, self._xscale(), 1, 0.0,
                )  # fmt: skip
                if not math.isfinite(change):
                    self.started = self.have_J = False
                    raise RodHypothesisError("rod hypothesis: S not finite")
        if self.building:
            self._installed |= self.advance_build(BUILD_BUDGET)

    def onset(self, s: RodSample) -> bool:
        """A contact's first Jacobian, for the steps until the full one is built: the
        residual's at zero load (exact there; cables held only). False where not used."""
        if self.hold != 0:
            return False
        ok = tb.onset_factor(
            self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L,
            self.el_unit, self.el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node,
            self.hold, self._xscale(), self.LU, self.piv, self.S,
        )  # fmt: skip
        self.have_J = self.approx = bool(ok)
        self.stale = self.slow = False
        self._age = 0
        return bool(ok)

    def refine_s(self, s: RodSample, n_iter: int) -> float:
        """Bring S to the current state on the cached LU (:func:`refine_sensitivity`)."""
        change = tk.refine_sensitivity(
            self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L, self.el_unit,
            self.el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node, self.hold, self.LU,
            self.piv, self.S, self._xscale(), n_iter, 0.0,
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
        info = self._info
        self.slow = info[2] > SLOW_CONTRACTION * info[1] and info[2] > 1e-12
        return int(status)

    def fit(self, refreshed: bool) -> RodFit:
        sigma = 1.0 if self.kind == KIND_MOMENT else float(self.x[2])
        info = self._info.tolist()  # Python floats at once: no numpy scalars
        return fill_frozen(RodFit, {
            "torque_base": self._torque.copy(), "force_base": self._force.copy(),
            "x": self.x.copy(), "sigma": sigma, "sigma_std": info[4], "chi2": info[0],
            "steps": int(info[5]), "refreshed": refreshed,
        })  # fmt: skip

    def first_steps(
        self, s: RodSample, dM: FloatArray, w: FloatArray, spread: bool
    ) -> RodFit | None:
        """A contact's first sample, from :meth:`start`: with ``spread``, chord steps on
        the zero-load Jacobian (:meth:`onset`) while the full one is built over the next
        ticks (None where that Jacobian does not contract: the linear values stand in);
        else a Jacobian built here and four steps."""
        if not spread:
            self.refresh(s)
            self.steps(s, dM, w, 4, 1e-9)
            self._last_fit = self.fit(True)
            return self._last_fit
        if not self.onset(s):
            self.begin_build(s)
            return None
        self.steps(s, dM, w, 2, 1e-9)
        self.begin_build(s)
        if self._info[2] > self._info[7] + 1e-12:
            return None  # no contraction over the steps
        self._last_fit = self.fit(False)
        return self._last_fit

    def track(
        self, s: RodSample, dM: FloatArray, w: FloatArray, refresh_ok: bool, spread: bool
    ) -> RodFit | None:
        """The loop's step: a Jacobian refresh if needed (built over ticks with
        ``spread``, else here if ``refresh_ok``), S brought up to date every other tick,
        then one step. None while there is no Jacobian that contracts yet (the onset)."""
        refreshed = installed = False
        if spread:
            prog = self._b.prog  # the build's progress (``building``, read twice per tick)
            if self.defer:
                installed, self._installed = self._installed, False
            elif prog.item(0) != tb.PH_IDLE:
                installed = self.advance_build(BUILD_BUDGET)
            if prog.item(0) == tb.PH_IDLE and (self.slow or self.needs_refresh(s.q)):
                self.begin_build(s)
        elif self.needs_refresh(s.q) and refresh_ok:
            self.refresh(s)
            refreshed = True
        if not self.have_J:
            if self.building:
                return None  # the first Jacobian is on its way
            raise RodHypothesisError("rod hypothesis: no Jacobian yet")
        self._age += 1
        # S drifts slowly: every REFINE_EVERY ticks keeps it current (every tick on the
        # onset's Jacobian); with ``defer`` after the tick's outputs, in advance_deferred
        # (on this sample, at the state after the step: 25–60 µs off the tick's path)
        due = self._age % REFINE_EVERY == 0
        refine = self.approx or installed or (due and not self.defer)
        self._refine_due = self.defer and due and not refine
        status = self._tick(s, dM, w, refine, not self.approx, True)
        if status == tk.ST_FAIL:
            self.started = self.have_J = False
            raise RodHypothesisError("rod hypothesis: no solution in the model's range")
        if status == tb.TK_UNDONE:
            if self.approx:
                # the onset's Jacobian no longer contracts: the linear values until the
                # full one is installed
                return None
            # the old Jacobian sent the state away from equilibrium: the steps again on a
            # Jacobian built here and now (rare: it bounds the error where the build is
            # late; a jump in the data is followed on the old one, in tb.tick)
            self.refresh(s)
            self.stats["rescues"] += 1
            refreshed = True
            self._refine_due = False  # S exact on the new Jacobian
            # the steps on it, following the jump as tb.tick does (S brought to where they
            # go: two plain steps left σ of a point force up to 0.06 short)
            status = self._tick(s, dM, w, False, True, False)
            if status == tk.ST_FAIL:
                self.started = self.have_J = False
                raise RodHypothesisError("rod hypothesis: no solution in the model's range")
        self.stale = status == tk.ST_STALE
        r_before, r_after = self._info[1:3].tolist()  # Python floats: no numpy scalars
        self.slow = r_after > SLOW_CONTRACTION * r_before and r_after > 1e-12
        self._last_fit = self.fit(refreshed or installed)
        return self._last_fit

    def _tick(
        self, s: RodSample, dM: FloatArray, w: FloatArray, refine: bool, follow: bool, undo: bool
    ) -> int:
        """:func:`._track_build.tick` on this hypothesis: its status."""
        status = tb.tick(
            self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L, self.el_unit,
            self.el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node, self.hold, self.LU,
            self.piv, self.S, dM, w, s.free, self.zscale, refine, follow, undo, self._torque,
            self._force, self._info,
        )  # fmt: skip
        return int(status)

    def converge(self, s: RodSample, dM: FloatArray, w: FloatArray) -> RodFit:
        """Steps until the step is below 1e-10 of the unknowns' scale with S current at the
        solution (:func:`._track_build.converge`): the rod model's least-squares solution."""
        self._b.prog[0] = tb.PH_IDLE
        st = self._st
        st[:] = (self.have_J and not self.approx, self.stale, self._age, 0)
        code = tb.converge(
            self.z, self.x, self.kind, self.c, self.n_el, s.frames, s.uv, self.L, self.el_unit,
            self.el_h, self.unit_first, self.K, s.tau, s.b, self.ld_node, self.hold, self.LU,
            self.piv, self.S, dM, w, s.free, self.zscale, s.q, self._q_J, self._x_J, st,
            self.max_age, self.drift, self._last_fit is not None, self._torque, self._force,
            self._info,
        )  # fmt: skip
        self.have_J, self.stale, self._age = bool(st[0]), bool(st[1]), int(st[2])
        self.approx = False
        self.stats["refreshes"] += int(st[3])
        if code == tb.CV_FAIL:
            self.started = self.have_J = False
            raise RodHypothesisError("rod hypothesis: no solution in the model's range")
        if code != tb.CV_OK:
            raise RodHypothesisError("rod hypothesis: did not converge")
        self._last_fit = self.fit(bool(st[3] > 0))
        return self._last_fit


class _BuildBuffers:
    """A Jacobian being built over ticks: the base point (z (n,), x (p,), element lengths
    h (ne,), the sample's frames (N + 1, 4, 4), uv, b (N, 2), tau (N,), q (N, 2), the load
    scale xs (p,)), the columns J (n, n) (then its LU, pivots piv (n,)), Rx (n, p), the
    base residual r0 (n,), S (n, p) and the progress prog (2,)."""

    def __init__(self, n: int, p: int, ne: int, N: int) -> None:
        self.z, self.x, self.h = np.empty(n), np.empty(p), np.empty(ne)
        self.frames, self.uv, self.b = np.empty((N + 1, 4, 4)), np.empty((N, 2)), np.empty((N, 2))
        self.tau, self.q, self.xs = np.empty(N), np.empty((N, 2)), np.empty(p)
        self.J, self.Rx, self.r0 = np.empty((n, n)), np.empty((n, p)), np.empty(n)
        self.piv, self.S = np.zeros(n, dtype=np.int64), np.empty((n, p))
        self.prog = np.zeros(2, dtype=np.int64)
