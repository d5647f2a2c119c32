"""Numba kernels of the tracked rod-model estimate (:mod:`cathsense.estimation.rod_track`).

A hypothesis (a pure moment at unit c's end disk, or a force normal to the backbone at σ of
unit c) has load parameters x: the moment's two components in frame {c−1}, or the force's
two components in the constant-curvature cross-section frame at σ, and σ. The rod model's
residual R(z, x) (:mod:`._rod_kernels`) ties the rod's unknowns z to them; what the cables
read is linear in z: ΔM_k = λ_k − λ_(k+1) − M_k(free).

One step is Gauss–Newton on the observation misfit with the rod's equilibrium as the
constraint, linearised with a cached factorisation of J = ∂R/∂z and the cached
S = ∂z/∂x = −J⁻¹ ∂R/∂x:

    dz₀ = −J⁻¹ R(z, x),   G = W D S,   e = W (D (z + dz₀) − M_free − ΔM)
    dx = −(GᵀG)⁻¹ Gᵀ e,   z ← z + dz₀ + S dx,   x ← x + dx

With J and S current this is Newton on R and Gauss–Newton on x; reused from an earlier
tick (a chord step) it still converges to R = 0, at a linear rate.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense._kernels.kinematics import compose, unit_transform_uv
from cathsense.estimation import _rod_kernels as rk

KIND_MOMENT = 0
KIND_FORCE = 1
SIGMA_MIN = 0.02

ST_OK = 0
ST_STALE = 1  # converging too slowly for the cached Jacobian: refresh it
ST_FAIL = 2  # non-finite, or outside the model's range


@njit(cache=True)
def lu_step(A, piv, k):  # type: ignore[no-untyped-def]
    """Step k of :func:`lu_factor` (pivot search, swap, elimination below row k); False if
    column k has no pivot."""
    n = A.shape[0]
    pk = k
    big = abs(A[k, k])
    for i in range(k + 1, n):
        if abs(A[i, k]) > big:
            big, pk = abs(A[i, k]), i
    piv[k] = pk
    if big == 0.0 or not math.isfinite(big):
        return False
    if pk != k:
        for j in range(n):
            A[k, j], A[pk, j] = A[pk, j], A[k, j]
    inv = 1.0 / A[k, k]
    for i in range(k + 1, n):
        f = A[i, k] * inv
        A[i, k] = f
        if f != 0.0:
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
    return True


@njit(cache=True)
def lu_factor(A, piv):  # type: ignore[no-untyped-def]
    """LU with partial pivoting of A (n, n) in place, pivots into piv (n,); False if singular.

    Here rather than LAPACK: numba's LAPACK calls go through a threaded BLAS, which on a
    loaded machine costs 20–50× its single-thread time.
    """
    k = 0
    while k < A.shape[0] and lu_step(A, piv, k):
        k += 1
    return k == A.shape[0]


@njit(cache=True, fastmath={"reassoc", "contract"})
def lu_solve(LU, piv, x):  # type: ignore[no-untyped-def]
    """Solve A·y = x in place, with LU, piv from :func:`lu_factor` (the dot products
    reassociated, so that they vectorise: 1.3× here at n ≈ 100)."""
    n = LU.shape[0]
    for k in range(n):
        pk = piv[k]
        if pk != k:
            x[k], x[pk] = x[pk], x[k]
    for i in range(n):
        acc = 0.0
        for j in range(i):
            acc += LU[i, j] * x[j]
        x[i] -= acc
    for i in range(n - 1, -1, -1):
        acc = 0.0
        for j in range(i + 1, n):
            acc += LU[i, j] * x[j]
        x[i] = (x[i] - acc) / LU[i, i]


@njit(cache=True)
def cc_frames(uv, L, frames):  # type: ignore[no-untyped-def]
    """Constant-curvature frames (N + 1, 4, 4) of uv (N, 2), written into ``frames``."""
    frames[0] = np.eye(4)
    T_i = np.empty((4, 4))
    for i in range(uv.shape[0]):
        unit_transform_uv(uv[i, 0], uv[i, 1], L[i], T_i)
        compose(frames[i], T_i, frames[i + 1])


@njit(cache=True)
def _set_h(kind, c, n_el, L, sigma, el_h):  # type: ignore[no-untyped-def]
    """Element lengths: n_el per unit, unit c cut at σ for a force (n_el each side)."""
    idx = 0
    for i in range(L.size):
        if kind == KIND_FORCE and i == c:
            for _ in range(n_el):
                el_h[idx] = sigma * L[i] / n_el
                idx += 1
            for _ in range(n_el):
                el_h[idx] = (1.0 - sigma) * L[i] / n_el
                idx += 1
        else:
            for _ in range(n_el):
                el_h[idx] = L[i] / n_el
                idx += 1


@njit(cache=True)
def _loads(kind, c, x, frames, uv, L, F, Nm):  # type: ignore[no-untyped-def]
    """The hypothesis' load (F, Nm (1, 3), frame {0}) from its parameters x."""
    if kind == KIND_MOMENT:
        for a in range(3):
            F[0, a] = 0.0
            Nm[0, a] = frames[c, a, 0] * x[0] + frames[c, a, 1] * x[1]
    else:
        s = x[2]
        T_sub = np.empty((4, 4))
        P = np.empty((4, 4))
        unit_transform_uv(s * uv[c, 0], s * uv[c, 1], s * L[c], T_sub)
        compose(frames[c], T_sub, P)
        for a in range(3):
            F[0, a] = P[a, 0] * x[0] + P[a, 1] * x[1]
            Nm[0, a] = 0.0


@njit(cache=True)
def hyp_residual(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    F, Nm, Rn, pn, out,
):  # fmt: skip
    """R(z, x) into out; sets el_h (σ) and the load F, Nm (1, 3); nodes into Rn, pn."""
    if kind == KIND_FORCE:
        _set_h(kind, c, n_el, L, x[2], el_h)
    _loads(kind, c, x, frames, uv, L, F, Nm)
    rk.residual(z, el_unit, el_h, unit_first, K, tau, b, ld_node, F, Nm, hold, Rn, pn, out)


@njit(cache=True)
def _inv_small(A):  # type: ignore[no-untyped-def]
    """Inverse of a symmetric positive 2×2 or 3×3 matrix (adjugate over determinant)."""
    p = A.shape[0]
    out = np.empty((p, p))
    if p == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        out[0, 0], out[1, 1] = A[1, 1] / det, A[0, 0] / det
        out[0, 1], out[1, 0] = -A[0, 1] / det, -A[1, 0] / det
        return out
    for i in range(3):
        for j in range(3):
            i1, i2 = (j + 1) % 3, (j + 2) % 3
            j1, j2 = (i + 1) % 3, (i + 2) % 3
            out[i, j] = A[i1, j1] * A[i2, j2] - A[i1, j2] * A[i2, j1]
    det = A[0, 0] * out[0, 0] + A[0, 1] * out[1, 0] + A[0, 2] * out[2, 0]
    for i in range(3):
        for j in range(3):
            out[i, j] /= det
    return out


@njit(cache=True)
def _misfit(z, c, w, free, dM, ne, e):  # type: ignore[no-untyped-def]
    """e = W (D z − M_free − ΔM) over units 0…c, (2(c+1),); returns Σ e²."""
    N = free.shape[0]
    off = 3 * ne
    cost = 0.0
    for k in range(c + 1):
        for a in range(2):
            lam = z[off + 2 * k + a]
            if k + 1 < N:
                lam -= z[off + 2 * (k + 1) + a]
            v = w[k] * (lam - free[k, a] - dM[k, a])
            e[2 * k + a] = v
            cost += v * v
    return cost


@njit(cache=True)
def track(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    LU, piv, S, dM, w, free, zscale, xscale, n_steps, tol, torque, force, info,
):  # fmt: skip
    """Up to ``n_steps`` steps (module docstring) from (z, x), in place; stops once the
    step is below ``tol`` (relative to zscale, xscale).

    Writes torque (3,) (the moment, or the force's torque about the rod's o_(c−1)) and
    force (3,) in frame {0}; info (8,): [χ² of the fit, |R| before the last step, |R|
    after it, the last step's size, σ's std, steps taken, the largest twist (rad), |R|
    before the first step].
    Returns ST_OK, ST_STALE (the last step contracted |R| by less than 4×) or ST_FAIL.
    """
    n, p = z.size, x.size
    ne = el_h.size
    N = L.size
    m = 2 * (c + 1)
    F = np.empty((1, 3))
    Nm = np.empty((1, 3))
    Rn = np.empty((ne + 1, 3, 3))
    pn = np.empty((ne + 1, 3))
    r = np.empty(n)
    dz = np.empty(n)
    zt = np.empty(n)
    e = np.empty(m)
    G = np.empty((m, p))
    A = np.empty((p, p))
    g = np.empty(p)
    args = (frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold)
    off = 3 * ne
    r_before = 0.0
    r_first = 0.0
    big = 0.0
    cov_ss = 0.0
    steps = 0
    for _ in range(n_steps):
        hyp_residual(z, x, kind, c, n_el, *args, F, Nm, Rn, pn, r)
        r_before = math.sqrt(np.sum(r * r))
        if steps == 0:
            r_first = r_before
        for a in range(n):
            dz[a] = -r[a]
        lu_solve(LU, piv, dz)
        for a in range(n):
            zt[a] = z[a] + dz[a]
        _misfit(zt, c, w, free, dM, ne, e)
        for k in range(c + 1):
            for a in range(2):
                ia = off + 2 * k + a
                for j in range(p):
                    s = S[ia, j]
                    if k + 1 < N:
                        s -= S[ia + 2, j]
                    G[2 * k + a, j] = w[k] * s
        for i in range(p):
            acc = 0.0
            for k in range(m):
                acc += G[k, i] * e[k]
            g[i] = -acc
            for j in range(p):
                acc = 0.0
                for k in range(m):
                    acc += G[k, i] * G[k, j]
                A[i, j] = acc
        tr = 0.0
        for i in range(p):
            tr += A[i, i]
        for i in range(p):
            A[i, i] += 1e-13 * tr + 1e-300
        Ainv = _inv_small(A)
        dx = Ainv @ g
        if kind == KIND_FORCE:
            s_new = min(max(x[2] + dx[2], SIGMA_MIN), 1.0)
            if s_new != x[2] + dx[2]:
                # σ at its bound: the force components by least squares with σ's step fixed
                ds = s_new - x[2]
                a00, a01, a11 = A[0, 0], A[0, 1], A[1, 1]
                g0, g1 = g[0] - A[0, 2] * ds, g[1] - A[1, 2] * ds
                det = a00 * a11 - a01 * a01
                dx[0] = (a11 * g0 - a01 * g1) / det
                dx[1] = (-a01 * g0 + a00 * g1) / det
                dx[2] = ds
            cov_ss = Ainv[2, 2]
        big = 0.0
        for a in range(n):
            acc = dz[a]
            for j in range(p):
                acc += S[a, j] * dx[j]
            z[a] += acc
            big = max(big, abs(acc) / zscale[a])
        for j in range(p):
            x[j] += dx[j]
            big = max(big, abs(dx[j]) / xscale[j])
        steps += 1
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(x))):
            return ST_FAIL
        if big < tol:
            break
    hyp_residual(z, x, kind, c, n_el, *args, F, Nm, Rn, pn, r)
    r_after = math.sqrt(np.sum(r * r))
    cost = _misfit(z, c, w, free, dM, ne, e)
    # a unit twisted by more than half a turn, or curled beyond a full circle, is no
    # catheter: outside the model's range (as RodModel.solve)
    twist_max = 0.0
    for i in range(N):
        tw = 0.0
        for el in range(unit_first[i], unit_first[i + 1]):
            tw += el_h[el] * z[3 * el + 2]
            curl = math.sqrt(z[3 * el] ** 2 + z[3 * el + 1] ** 2) * L[i]
            if curl > 2.0 * math.pi:
                return ST_FAIL
        twist_max = max(twist_max, abs(tw))
    if twist_max > math.pi or not (math.isfinite(r_after) and math.isfinite(cost)):
        return ST_FAIL
    if kind == KIND_MOMENT:
        for a in range(3):
            torque[a] = Nm[0, a]
            force[a] = 0.0
    else:
        o = unit_first[c]
        ld = ld_node[0]
        d0, d1, d2 = pn[ld, 0] - pn[o, 0], pn[ld, 1] - pn[o, 1], pn[ld, 2] - pn[o, 2]
        f0, f1, f2 = F[0, 0], F[0, 1], F[0, 2]
        torque[0] = d1 * f2 - d2 * f1
        torque[1] = d2 * f0 - d0 * f2
        torque[2] = d0 * f1 - d1 * f0
        for a in range(3):
            force[a] = F[0, a]
    info[0] = cost
    info[1] = r_before
    info[2] = r_after
    info[3] = big
    info[4] = math.sqrt(max(cov_ss, 0.0))
    info[5] = steps
    info[6] = twist_max
    info[7] = r_first
    if r_after > 0.25 * r_before and r_after > 1e-12:
        return ST_STALE
    return ST_OK


@njit(cache=True)
def sample_inputs(uv, T, L, r, K, frames, b, tau, free):  # type: ignore[no-untyped-def]
    """One sample's inputs of every hypothesis, in place: the constant-curvature frames
    (N + 1, 4, 4), the held curvature b (N, 2) = β(−sin α, cos α), the cables' torsional
    stiffening τ_i = Σ_{k≥i} Σ_j T_kj r_k² (N,) and the rod's free moments (N, 2).
    uv (N, 2), T (N, 3), L, r (N,), K (N, 3)."""
    N = uv.shape[0]
    cc_frames(uv, L, frames)
    acc = 0.0
    for i in range(N - 1, -1, -1):
        b[i, 0] = -uv[i, 1]
        b[i, 1] = uv[i, 0]
        acc += (T[i, 0] + T[i, 1] + T[i, 2]) * r[i] * r[i]
        tau[i] = acc
    for i in range(N):
        for a in range(2):
            free[i, a] = K[i, 0] * b[i, a] / L[i]
            if i + 1 < N:
                free[i, a] -= K[i + 1, 0] * b[i + 1, a] / L[i + 1]


@njit(cache=True)
def refine_sensitivity(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    LU, piv, S, xscale, n_iter, tol,
):  # fmt: skip
    """Bring S = ∂z/∂x to the current (z, x) without a new Jacobian: S is exact where R does
    not change along (S_j, e_j); the change per unit step, d_j (a directional difference,
    one residual each), is removed by a chord step S_j ← S_j − J⁻¹ d_j on the cached LU.

    Up to ``n_iter`` passes, ending after one whose change is below ``tol``; returns the
    last pass's largest relative change of a column. With S current, a chord step's fixed
    point is the exact least-squares solution, whatever the age of the LU (which then
    only sets the rate of convergence).
    """
    n, p = z.size, x.size
    ne = el_h.size
    F = np.empty((1, 3))
    Nm = np.empty((1, 3))
    Rn = np.empty((ne + 1, 3, 3))
    pn = np.empty((ne + 1, 3))
    r0 = np.empty(n)
    rp = np.empty(n)
    zt = np.empty(n)
    d = np.empty(n)
    args = (frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold)
    hyp_residual(z, x, kind, c, n_el, *args, F, Nm, Rn, pn, r0)
    change = 0.0
    for _ in range(n_iter):
        change = 0.0
        for j in range(p):
            h = 1e-7 * xscale[j]
            if kind == KIND_FORCE and j == 2 and x[2] + h > 1.0:
                h = -h
            for a in range(n):
                zt[a] = z[a] + h * S[a, j]
            old = x[j]
            x[j] = old + h
            hyp_residual(zt, x, kind, c, n_el, *args, F, Nm, Rn, pn, rp)
            x[j] = old
            for a in range(n):
                d[a] = (rp[a] - r0[a]) / h
            lu_solve(LU, piv, d)
            num = 0.0
            den = 0.0
            for a in range(n):
                S[a, j] -= d[a]
                num += d[a] * d[a]
                den += S[a, j] * S[a, j]
            change = max(change, math.sqrt(num / max(den, 1e-300)))
        if change < tol:
            break
    if kind == KIND_FORCE:
        _set_h(kind, c, n_el, L, x[2], el_h)
    return change
