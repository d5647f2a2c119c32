"""Contact hypotheses solved on the nonlinear rod model (:mod:`.rod_model`).

The linear estimate (constant-curvature observation, PHYSICS.md §4b) starts a
Levenberg–Marquardt solve of the same hypotheses, with the rod model as the
observation equation: ΔM_k(w) = M_k(rod, q, w) − M_k(rod, q, 0) for the units
k ≤ c that the contact changes, weighted by ΔM's noise.

- pure moment N ⊥ z_(c−1) at unit c's end disk (2 unknowns, the article's torque);
- a point force normal to the backbone at σ of unit c (3 unknowns, c ≥ 2), which
  gives the torque about o_(c−1) in the rod's loaded shape;
- a force at a known σ (2 unknowns, e.g. a bench fixture).

Milliseconds per estimate (0.3–1 ms per rod solve, a few dozen solves): for
offline analysis, or at a reduced rate beside the 1 kHz linear estimator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from cathsense.estimation.dm_noise import whiten_residual
from cathsense.estimation.estimator import ContactEstimate
from cathsense.estimation.rod_model import RodModel, RodSolveError
from cathsense.kinematics import arc_points, forward
from cathsense.statics.loads import PointLoad
from cathsense.util.types import FloatArray

CHI2_TOL = 1e-4  # the rod solves' convergence in χ² (whitened ΔM): see _levenberg_marquardt


@dataclass(frozen=True)
class RodEstimate:
    """torque_base (3,): the pure moment, or the torque about o_(c−1) of the force;
    force_base (3,) (zeros for a moment), sigma (1.0 for a moment); cost: χ² at the
    solution; converged: the solve met its step tolerance."""

    torque_base: FloatArray
    force_base: FloatArray
    sigma: float
    cost: float
    iterations: int
    converged: bool


def _levenberg_marquardt(
    resid: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    scale: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    max_iter: int = 30,
    chi2_tol: float = CHI2_TOL,
) -> tuple[FloatArray, float, int, bool]:
    """Minimise |resid(x)|² from x0, forward-difference Jacobian, steps clipped to bounds.

    resid is whitened, so |resid|² is a χ². Converged: the step is negligible, the cost
    stopped falling (relative 1e-10), or the solve's progress says it is at its minimum
    to a χ² tolerance: the Gauss–Newton decrement gᵀA⁻¹g over the parameters not held at
    a bound (the χ² a full Gauss–Newton step would still gain) below it, or an undamped
    step (λ ≤ 1e-3) that gained less. The tolerance is ``chi2_tol`` times the reduced χ²
    (cost/dof, at least 1): the parameters' standard errors grow as √(cost/dof) where the
    hypothesis does not fit ΔM, so at 1e-4 they are within ~1 % of a standard error of
    the minimum either way. A misfit (cost ≫ dof) otherwise crawls to max_iter.
    """
    x = x0.copy()
    r = resid(x)
    lam = 1e-4
    dof = max(r.size - x.size, 1)
    for it in range(1, max_iter + 1):
        tol = chi2_tol * max(1.0, float(r @ r) / dof)
        J = np.empty((r.size, x.size))
        for k in range(x.size):
            h = 1e-6 * scale[k]
            xp = x.copy()
            xp[k] = xp[k] + h if xp[k] + h <= upper[k] else xp[k] - h
            J[:, k] = (resid(xp) - r) / (xp[k] - x[k])
        A = J.T @ J
        g = J.T @ r
        # a parameter at a bound that the descent pushes outward is held there
        held = ((x >= upper) & (g < 0)) | ((x <= lower) & (g > 0))
        f = ~held
        try:
            decrement = float(g[f] @ np.linalg.solve(A[np.ix_(f, f)], g[f])) if f.any() else 0.0
        except np.linalg.LinAlgError:
            decrement = math.inf
        if 0.0 <= decrement <= tol:
            return x, float(r @ r), it, True
        for _ in range(12):
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-300), g)
            x_new = np.clip(x + step, lower, upper)
            try:
                r_new = resid(x_new)
            except RodSolveError:  # a step past the model's range: shorten it
                lam *= 10.0
                continue
            if r_new @ r_new <= r @ r:
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
        else:
            return x, float(r @ r), it, True  # no descent left: a minimum to tolerance
        # converged: the step is negligible, or the cost has stopped falling (a hypothesis
        # that does not fit the load ends here, at its best fit, instead of at max_iter)
        gain = float(r @ r - r_new @ r_new)
        done = (
            bool(np.all(np.abs(x_new - x) <= 1e-9 * scale))
            or gain <= 1e-10 * float(r @ r)
            or (gain <= tol and lam <= 1e-3)
        )
        x, r = x_new, r_new
        if done:
            return x, float(r @ r), it, True
    return x, float(r @ r), max_iter, False


class _Observer:
    """ΔM (N, 2) of the rod model at fixed q and tensions, warm-started solve to solve."""

    def __init__(
        self, model: RodModel, q: FloatArray, tensions: FloatArray, cut: PointLoad | None = None
    ) -> None:
        """cut: a load-free mesh node (a zero load), so that a moment hypothesis meshes as a
        force at that point does and the force's solve can start from its solution."""
        self.model, self.q, self.T = model, q, tensions
        self.free = model.free_carried(q)
        self.free[:-1] -= self.free[1:].copy()
        self._z: FloatArray | None = None
        self._Jinv: FloatArray | None = None
        self._cut = cut

    def warm_from(self, other: _Observer) -> None:
        """Start from another observer's last solution (the same mesh size)."""
        self._z, self._Jinv = other._z, other._Jinv

    def __call__(self, load: PointLoad) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(ΔM (N, 2), load point (3,), o_i for every unit base (N+1, 3))."""
        loads = [load] if self._cut is None else [load, self._cut]
        st = self.model.solve(self.q, self.T, loads, self._z, self._Jinv)
        self._z, self._Jinv = st.z, st.jacobian_inv
        return st.moments_Nm - self.free, st.load_points_m[0], st.T_0_i[:, :3, 3]

    def residual(
        self, load: PointLoad, dM: FloatArray, unit: int, weight: FloatArray
    ) -> FloatArray:
        """The weighted misfit of ΔM over the units 1…c the contact changes, (2(c+1),);
        weight: :func:`_weight` of ΔM's noise."""
        d, _, _ = self(load)
        return whiten_residual(d[: unit + 1] - dM[: unit + 1], weight[: unit + 1])


def _weight(dM_std: FloatArray, whiten: FloatArray | None) -> FloatArray:
    """Each unit's weight: its 2 × 2 whitening (N, 2, 2) where given, else 1/dM_std (N,)."""
    if whiten is not None:
        return np.asarray(whiten, dtype=float)
    return np.asarray(1.0 / np.asarray(dM_std, dtype=float))


def solve_moment(
    model: RodModel,
    q: FloatArray,
    tensions: FloatArray,
    dM: FloatArray,
    unit: int,
    dM_std: FloatArray,
    torque0_base: FloatArray,
    whiten: FloatArray | None = None,
) -> RodEstimate:
    """Pure moment ⊥ z_(c−1) at the end disk of ``unit`` (0-based) from ΔM (N, 2).

    dM_std (N,): ΔM's noise per unit; torque0_base (3,): the starting estimate; whiten
    (N, 2, 2): each unit's whitening of ΔM, in place of dM_std where given
    (:mod:`.dm_noise`).
    """
    obs = _Observer(model, q, tensions)
    return _solve_moment(obs, dM, unit, _weight(dM_std, whiten), torque0_base)


def _solve_moment(
    obs: _Observer, dM: FloatArray, unit: int, wt: FloatArray, torque0_base: FloatArray
) -> RodEstimate:
    R = forward(obs.model.robot, obs.q)[unit, :3, :2]

    def resid(n: FloatArray) -> FloatArray:
        return obs.residual(PointLoad(unit, 1.0, moment=R @ n), dM, unit, wt)

    n0 = R.T @ np.asarray(torque0_base, float)
    s = max(float(np.linalg.norm(n0)), 1e-6)
    big = np.full(2, np.inf)
    n, cost, it, ok = _levenberg_marquardt(resid, n0, np.full(2, s), -big, big)
    return RodEstimate(R @ n, np.zeros(3), 1.0, cost, it, ok)


def solve_force(
    model: RodModel,
    q: FloatArray,
    tensions: FloatArray,
    dM: FloatArray,
    unit: int,
    dM_std: FloatArray,
    force0_base: FloatArray,
    sigma0: float,
    sigma_known: bool = False,
    whiten: FloatArray | None = None,
) -> RodEstimate:
    """A force normal to the backbone at σ of ``unit`` (0-based), from ΔM (N, 2).

    σ is solved for (start sigma0) unless ``sigma_known``. The normal plane is that of
    the unloaded constant-curvature shape at q, as the estimator knows it. whiten: as in
    :func:`solve_moment`.
    """
    obs = _Observer(model, q, tensions)
    wt = _weight(dM_std, whiten)
    return _solve_force(obs, dM, unit, wt, force0_base, sigma0, sigma_known)


def _solve_force(
    obs: _Observer,
    dM: FloatArray,
    unit: int,
    wt: FloatArray,
    force0_base: FloatArray,
    sigma0: float,
    sigma_known: bool = False,
) -> RodEstimate:
    model, q = obs.model, obs.q

    def basis(sigma: float) -> FloatArray:
        return arc_points(model.robot, q, unit, [sigma])[0, :3, :2]

    def load(x: FloatArray) -> PointLoad:
        sigma = sigma0 if sigma_known else float(x[2])
        return PointLoad(unit, sigma, force=basis(sigma) @ x[:2])

    def resid(x: FloatArray) -> FloatArray:
        return obs.residual(load(x), dM, unit, wt)

    f0 = basis(sigma0).T @ np.asarray(force0_base, float)
    s = max(float(np.linalg.norm(f0)), 1e-6)
    if sigma_known:
        x0, sc = f0.copy(), np.array([s, s])
        lo, hi = np.full(2, -np.inf), np.full(2, np.inf)
    else:
        x0, sc = np.array([f0[0], f0[1], sigma0]), np.array([s, s, 1.0])
        lo = np.array([-np.inf, -np.inf, 0.02])
        hi = np.array([np.inf, np.inf, 1.0])
    x, cost, it, ok = _levenberg_marquardt(resid, x0, sc, lo, hi)
    ld = load(x)
    _, p, o = obs(ld)
    torque = np.cross(p - o[unit], ld.force)
    return RodEstimate(torque, ld.force, ld.sigma, cost, it, ok)


def refine_estimate(
    model: RodModel,
    est: ContactEstimate,
    q: FloatArray,
    tensions: FloatArray,
    dM_std: FloatArray,
    whiten: FloatArray | None = None,
) -> ContactEstimate:
    """The linear estimate ``est`` re-solved on the rod model (same hypotheses).

    dM_std (N,): ΔM's noise per unit; whiten (N, 2, 2): each unit's whitening instead
    (an anisotropic noise, e.g. a stuck cable's interval). Keeps the linear values where
    the rod solve fails (never a NaN).
    """
    c = est.contact_unit - 1
    if c < 0 or not est.valid:
        return est
    q = np.asarray(q, float)
    T = np.asarray(tensions, float)
    wt = _weight(dM_std, whiten)
    force = est.observable and est.force_base is not None and est.contact_s is not None
    # with a force to solve too, the moment's mesh gets a node at the force's start point,
    # so that the force's solve starts from the moment's solution instead of cold
    cut = PointLoad(c, float(est.contact_s)) if force and est.contact_s is not None else None
    obs = _Observer(model, q, T, cut)
    try:
        mom = _solve_moment(obs, est.dM, c, wt, est.torque_base)
    except (RodSolveError, np.linalg.LinAlgError):
        return est
    R = forward(model.robot, q)[c, :3, :2]
    out = replace(est, torque_base=mom.torque_base, torque_local=R.T @ mom.torque_base)
    if force and est.force_base is not None and est.contact_s is not None:
        try:
            obs_f = _Observer(model, q, T)
            obs_f.warm_from(obs)
            fo = _solve_force(obs_f, est.dM, c, wt, est.force_base, est.contact_s)
            out = replace(
                out,
                force_base=fo.force_base,
                contact_s=fo.sigma,
                torque_origin_base=fo.torque_base,
            )
        except (RodSolveError, np.linalg.LinAlgError):
            pass  # the force hypothesis keeps its linear solution
    finite = all(
        v is None or bool(np.all(np.isfinite(v)))
        for v in (out.torque_base, out.force_base, out.torque_origin_base)
    )
    return out if finite and math.isfinite(out.contact_s or 0.0) else est
