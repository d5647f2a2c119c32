"""Compiled fast path of the estimator for the constant-curvature observation model.

Same mathematics as :mod:`cathsense.estimation.solve`, fused so the 1 kHz loop
pays no Python overhead per unit. The σ-derivative of the force design matrix
is analytic: ∂G_F/∂σ = G_N(σ)·L_c·[t_c]× (the boundary term of the split
integral vanishes because the lever arm is zero at the load point), and the
normal-plane basis E = R_c[:, :2] moves as ∂E/∂σ = −t_c·(u_c, v_c).

ΔM's weights are 2 × 2 per unit (:mod:`cathsense.estimation.dm_noise`): the χ² test takes
the information matrix C_k⁻¹ (N, 2, 2), the solves the whitening C_k^(−1/2) (N, 2, 2).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense._kernels.kinematics import compose, unit_transform_uv
from cathsense._kernels.mean import load_sensitivity, point_pose

STATUS_OK = 0
STATUS_SHAPE = 1
STATUS_NONFINITE = 2
STATUS_NEGATIVE = 3
STATUS_LIMIT = 4


@njit(cache=True)
def sample_status(q: np.ndarray, T: np.ndarray, beta_max: np.ndarray) -> int:
    """Why a sample (q (N, 2), T (N, 3)) is invalid, as a STATUS_* code."""
    for i in range(q.shape[0]):
        for k in range(2):
            if not math.isfinite(q[i, k]):
                return STATUS_NONFINITE
        for j in range(3):
            if not math.isfinite(T[i, j]):
                return STATUS_NONFINITE
    for i in range(q.shape[0]):
        for j in range(3):
            if T[i, j] < 0.0:
                return STATUS_NEGATIVE
        if q[i, 1] < -1e-9 or q[i, 1] > beta_max[i] + 1e-9:
            return STATUS_LIMIT
    return STATUS_OK


@njit(cache=True)
def moment_solve(
    frames: np.ndarray,
    uv: np.ndarray,
    L: np.ndarray,
    c: int,
    dM_c: np.ndarray,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Pure moment ⊥ z_(c−1) at unit c's end disk: (torque_local (2,), torque_base (3,), ok)."""
    n_loc = np.zeros(2)
    n_base = np.zeros(3)
    T_s = np.empty((4, 4))
    T_sub = np.empty((4, 4))
    ok = moment_solve_into(frames, uv, L, c, dM_c, form, nodes, weights, T_s, T_sub, n_loc, n_base)
    return n_loc, n_base, ok


@njit(cache=True)
def moment_solve_into(
    frames: np.ndarray,
    uv: np.ndarray,
    L: np.ndarray,
    c: int,
    dM_c: np.ndarray,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
    T_s: np.ndarray,
    T_sub: np.ndarray,
    n_loc: np.ndarray,
    n_base: np.ndarray,
) -> bool:
    """As :func:`moment_solve`, writing into n_loc (2,), n_base (3,); scratch T_s, T_sub (4, 4)."""
    g = np.zeros((2, 3))
    n_nodes = 1 if form == 1 else nodes.shape[0]
    for k in range(n_nodes):
        if form == 1:
            for a in range(4):
                for b in range(4):
                    T_s[a, b] = frames[c, a, b]
            wk = 1.0
        else:
            unit_transform_uv(nodes[k] * uv[c, 0], nodes[k] * uv[c, 1], nodes[k] * L[c], T_sub)
            compose(frames[c], T_sub, T_s)
            wk = weights[k]
        for r in range(2):
            for j in range(3):
                g[r, j] += wk * T_s[j, r]
    a00 = a01 = a10 = a11 = 0.0
    for j in range(3):
        a00 -= g[0, j] * frames[c, j, 0]
        a01 -= g[0, j] * frames[c, j, 1]
        a10 -= g[1, j] * frames[c, j, 0]
        a11 -= g[1, j] * frames[c, j, 1]
    det = a00 * a11 - a01 * a10
    if abs(det) < 1e-300:
        return False
    n_loc[0] = (a11 * dM_c[0] - a01 * dM_c[1]) / det
    n_loc[1] = (-a10 * dM_c[0] + a00 * dM_c[1]) / det
    for j in range(3):
        n_base[j] = frames[c, j, 0] * n_loc[0] + frames[c, j, 1] * n_loc[1]
    return True


@njit(cache=True)
def _design(
    frames: np.ndarray,
    uv: np.ndarray,
    L: np.ndarray,
    c: int,
    sigma: float,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
    w: np.ndarray,
    A: np.ndarray,
    dA: np.ndarray,
    pose: np.ndarray,
) -> None:
    """Whitened ΔM design A (2(c+1), 2) in the normal-plane force, and ∂A/∂σ; w (N, 2, 2)
    the whitening of each unit's ΔM."""
    GF, GN = load_sensitivity(frames, uv, L, c, sigma, form, nodes, weights)
    point_pose(frames, uv, L, c, sigma, pose)
    t0, t1, t2 = pose[0, 2], pose[1, 2], pose[2, 2]
    Lc = L[c]
    # Q-space sensitivities for rows i ≤ c: G (2, 3) in F, Gs = ∂G/∂σ = GN·Lc·[t]×
    a_raw = np.empty((2, 2))
    da_raw = np.empty((2, 2))
    for i in range(c + 1):
        for r in range(2):
            for k in range(2):
                # S = −Q; ΔM_i = S_i − S_(i+1): take the difference of Q rows with sign
                a = 0.0
                da = 0.0
                for m in range(2):  # m = 0: row i, m = 1: row i + 1
                    row = i + m
                    if row > c:
                        continue
                    sgn = -1.0 if m == 0 else 1.0
                    e0, e1, e2 = pose[0, k], pose[1, k], pose[2, k]
                    g0, g1, g2 = GF[row, r, 0], GF[row, r, 1], GF[row, r, 2]
                    n0, n1, n2 = GN[row, r, 0], GN[row, r, 1], GN[row, r, 2]
                    # G·E
                    a += sgn * (g0 * e0 + g1 * e1 + g2 * e2)
                    # (GN·Lc·[t]×)·E: row vector GN·[t]× = (t × ... ) → GN · (t × e)
                    c0 = t1 * e2 - t2 * e1
                    c1 = t2 * e0 - t0 * e2
                    c2 = t0 * e1 - t1 * e0
                    da += sgn * Lc * (n0 * c0 + n1 * c1 + n2 * c2)
                    # G·∂E/∂σ with ∂E_k/∂σ = −t·uv_c[k]
                    da += sgn * (-(g0 * t0 + g1 * t1 + g2 * t2) * uv[c, k])
                a_raw[r, k] = a
                da_raw[r, k] = da
        for r in range(2):
            for k in range(2):
                A[2 * i + r, k] = w[i, r, 0] * a_raw[0, k] + w[i, r, 1] * a_raw[1, k]
                dA[2 * i + r, k] = w[i, r, 0] * da_raw[0, k] + w[i, r, 1] * da_raw[1, k]


@njit(cache=True)
def point_solve(
    frames: np.ndarray,
    uv: np.ndarray,
    L: np.ndarray,
    c: int,
    dM: np.ndarray,
    w: np.ndarray,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
    grid: int,
    max_iter: int,
) -> tuple[np.ndarray, float, float, np.ndarray, float, int]:
    """Force ⟂ backbone and its point on unit c ≥ 1 (0-based) from ΔM (N, 2).

    w: (N, 2, 2) whitening C^(−1/2) of each unit's ΔM (1/std times the identity for an
    isotropic noise). Returns (force_base (3,), σ, σ_std, torque about o_c (3,), cost,
    iterations).
    """
    m = 2 * (c + 1)
    y = np.empty(m)
    for i in range(c + 1):
        y[2 * i] = w[i, 0, 0] * dM[i, 0] + w[i, 0, 1] * dM[i, 1]
        y[2 * i + 1] = w[i, 1, 0] * dM[i, 0] + w[i, 1, 1] * dM[i, 1]
    A = np.empty((m, 2))
    dA = np.empty((m, 2))
    pose = np.empty((4, 4))
    best_cost = np.inf
    sigma = 0.5
    f = np.zeros(2)
    for g in range(1, grid + 1):
        s_try = g / grid
        _design(frames, uv, L, c, s_try, form, nodes, weights, w, A, dA, pose)
        AtA = A.T @ A
        Aty = A.T @ y
        det = AtA[0, 0] * AtA[1, 1] - AtA[0, 1] * AtA[1, 0]
        if abs(det) < 1e-300:
            continue
        f0 = (AtA[1, 1] * Aty[0] - AtA[0, 1] * Aty[1]) / det
        f1 = (-AtA[1, 0] * Aty[0] + AtA[0, 0] * Aty[1]) / det
        cost = 0.0
        for k in range(m):
            e = A[k, 0] * f0 + A[k, 1] * f1 - y[k]
            cost += e * e
        if cost < best_cost:
            best_cost = cost
            sigma = s_try
            f[0] = f0
            f[1] = f1
    J = np.empty((m, 3))
    res = np.empty(m)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        _design(frames, uv, L, c, sigma, form, nodes, weights, w, A, dA, pose)
        for k in range(m):
            res[k] = A[k, 0] * f[0] + A[k, 1] * f[1] - y[k]
            J[k, 0] = A[k, 0]
            J[k, 1] = A[k, 1]
            J[k, 2] = dA[k, 0] * f[0] + dA[k, 1] * f[1]
        JtJ = J.T @ J
        for d in range(3):
            JtJ[d, d] *= 1.0 + 1e-14
        step = -np.linalg.solve(JtJ, J.T @ res)
        f[0] += step[0]
        f[1] += step[1]
        new_sigma = min(max(sigma + step[2], 1e-6), 1.0)
        moved = abs(new_sigma - sigma)
        sigma = new_sigma
        if moved < 1e-13 and abs(step[0]) + abs(step[1]) <= 1e-13 * (
            abs(f[0]) + abs(f[1]) + 1e-300
        ):
            break
    _design(frames, uv, L, c, sigma, form, nodes, weights, w, A, dA, pose)
    cost = 0.0
    for k in range(m):
        res[k] = A[k, 0] * f[0] + A[k, 1] * f[1] - y[k]
        cost += res[k] * res[k]
        J[k, 0] = A[k, 0]
        J[k, 1] = A[k, 1]
        J[k, 2] = dA[k, 0] * f[0] + dA[k, 1] * f[1]
    JtJ = J.T @ J
    sigma_std = np.inf
    if abs(np.linalg.det(JtJ)) > 1e-300:
        cov = np.linalg.inv(JtJ)
        sigma_std = math.sqrt(max(cov[2, 2], 0.0))
    force = np.empty(3)
    torque = np.empty(3)
    for j in range(3):
        force[j] = pose[j, 0] * f[0] + pose[j, 1] * f[1]
    a0 = pose[0, 3] - frames[c, 0, 3]
    a1 = pose[1, 3] - frames[c, 1, 3]
    a2 = pose[2, 3] - frames[c, 2, 3]
    torque[0] = a1 * force[2] - a2 * force[1]
    torque[1] = a2 * force[0] - a0 * force[2]
    torque[2] = a0 * force[1] - a1 * force[0]
    return force, sigma, sigma_std, torque, cost, it


@njit(cache=True)
def delta_into(
    q: np.ndarray,
    T: np.ndarray,
    r: np.ndarray,
    phi: np.ndarray,
    K_over_L: np.ndarray,
    baseline: np.ndarray,
    use_model: bool,
    info: np.ndarray,
    uv: np.ndarray,
    dM: np.ndarray,
    chi2: np.ndarray,
) -> None:
    """ΔM (N, 2), χ² (N,) and uv (N, 2) of one valid sample, written in place (no allocation,
    so the batch loop can write straight into its output rows).

    use_model: the baseline is the free-space model at q; else ``baseline`` (N, 2).
    info (N, 2, 2): each unit's ΔM information matrix, χ²_i = ΔM_iᵀ info_i ΔM_i.
    """
    n = q.shape[0]
    for i in range(n):
        uv[i, 0] = q[i, 1] * math.cos(q[i, 0])
        uv[i, 1] = q[i, 1] * math.sin(q[i, 0])
    for i in range(n):
        mx = 0.0
        my = 0.0
        for j in range(3):
            mx -= r[i] * T[i, j] * math.sin(phi[i, j])
            my += r[i] * T[i, j] * math.cos(phi[i, j])
        if use_model:
            # free-space M_i = S_i − S_(i+1), S_i = (K_i/L_i)(−v_i, u_i)
            bx = -K_over_L[i] * uv[i, 1]
            by = K_over_L[i] * uv[i, 0]
            if i + 1 < n:
                bx += K_over_L[i + 1] * uv[i + 1, 1]
                by -= K_over_L[i + 1] * uv[i + 1, 0]
        else:
            bx = baseline[i, 0]
            by = baseline[i, 1]
        dM[i, 0] = mx - bx
        dM[i, 1] = my - by
        dx = dM[i, 0]
        dy = dM[i, 1]
        chi2[i] = dx * (info[i, 0, 0] * dx + info[i, 0, 1] * dy) + dy * (
            info[i, 1, 0] * dx + info[i, 1, 1] * dy
        )


@njit(cache=True)
def step(
    q: np.ndarray,
    T: np.ndarray,
    beta_max: np.ndarray,
    r: np.ndarray,
    phi: np.ndarray,
    K_over_L: np.ndarray,
    baseline: np.ndarray,
    use_model: bool,
    info: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """One sample's (status, ΔM (N, 2), χ² (N,), uv (N, 2)); zeros when invalid.

    info (N, 2, 2): ΔM's information matrix per unit (:func:`delta_into`)."""
    n = q.shape[0]
    dM = np.zeros((n, 2))
    chi2 = np.zeros(n)
    uv = np.zeros((n, 2))
    status = sample_status(q, T, beta_max)
    if status == STATUS_OK:
        delta_into(q, T, r, phi, K_over_L, baseline, use_model, info, uv, dM, chi2)
    return status, dM, chi2, uv


@njit(cache=True)
def batch(
    q: np.ndarray,
    T: np.ndarray,
    beta_max: np.ndarray,
    r: np.ndarray,
    phi: np.ndarray,
    L: np.ndarray,
    K_over_L: np.ndarray,
    baseline: np.ndarray,
    use_model: bool,
    info: np.ndarray,
    whiten: np.ndarray,
    chi2_on: float,
    chi2_off: float,
    debounce: int,
    handover: int,
    release: int,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
    solve_point: bool,
    T_0: np.ndarray,
) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
]:  # fmt: skip
    """The streaming estimator over a whole log, compiled; same state machine.

    q (S, N, 2), T (S, N, 3); baseline (S, N, 2) used where not use_model; info and
    whiten (S, N, 2, 2): each sample's ΔM information and whitening per unit.
    Returns valid (S,), unit (S,), dM (S, N, 2), torque_local (S, 2),
    torque_base (S, 3), observable (S,), force (S, 3), sigma (S,), sigma_std (S,),
    torque_origin (S, 3). Invalid samples hold the previous valid outputs.
    """
    n_s = q.shape[0]
    n = q.shape[1]
    valid = np.zeros(n_s, dtype=np.bool_)
    unit = np.zeros(n_s, dtype=np.int64)
    dM_out = np.zeros((n_s, n, 2))
    t_loc = np.zeros((n_s, 2))
    t_base = np.zeros((n_s, 3))
    obs = np.zeros(n_s, dtype=np.bool_)
    force = np.full((n_s, 3), np.nan)
    sig = np.full(n_s, np.nan)
    sig_std = np.full(n_s, np.nan)
    t_orig = np.full((n_s, 3), np.nan)
    on = np.zeros(n, dtype=np.bool_)
    below = np.zeros(n, dtype=np.int64)
    uv = np.empty((n, 2))
    frames = np.empty((n + 1, 4, 4))
    T_i = np.empty((4, 4))
    T_sub = np.empty((4, 4))
    chi2 = np.empty(n)
    reported = 0
    candidate = 0
    count = 0
    have_last = False
    for k in range(n_s):
        status = sample_status(q[k], T[k], beta_max)
        if status != STATUS_OK:
            if have_last:
                unit[k] = unit[k - 1]
                dM_out[k] = dM_out[k - 1]
                t_loc[k] = t_loc[k - 1]
                t_base[k] = t_base[k - 1]
                obs[k] = obs[k - 1]
                force[k] = force[k - 1]
                sig[k] = sig[k - 1]
                sig_std[k] = sig_std[k - 1]
                t_orig[k] = t_orig[k - 1]
            continue
        delta_into(
            q[k], T[k], r, phi, K_over_L, baseline[k], use_model, info[k], uv, dM_out[k], chi2
        )
        valid[k] = True
        have_last = True
        raw = 0
        for i in range(n):
            if on[i]:
                # released after ``release`` samples in a row below the release level
                below[i] = below[i] + 1 if chi2[i] <= chi2_off else 0
                on[i] = below[i] < release
            else:
                on[i] = chi2[i] > chi2_on
                below[i] = 0
            if on[i]:
                raw = i + 1
        if raw == reported:
            count = 0
        else:
            if raw == candidate:
                count += 1
            else:
                candidate = raw
                count = 1
            need = handover if 0 < raw < reported else debounce
            if count >= need:
                reported = raw
                count = 0
        unit[k] = reported
        if reported == 0:
            continue
        c = reported - 1
        frames[0] = T_0
        for i in range(c + 1):
            unit_transform_uv(uv[i, 0], uv[i, 1], L[i], T_i)
            compose(frames[i], T_i, frames[i + 1])
        if not moment_solve_into(
            frames, uv, L, c, dM_out[k, c], form, nodes, weights, T_i, T_sub, t_loc[k], t_base[k]
        ):
            continue
        if solve_point and c >= 1:
            f, s, s_std, tq, _, _ = point_solve(
                frames, uv, L, c, dM_out[k], whiten[k], form, nodes, weights, 10, 30
            )
            good = math.isfinite(s)
            for j in range(3):
                good = good and math.isfinite(f[j]) and math.isfinite(tq[j])
            if good:
                obs[k] = True
                force[k] = f
                sig[k] = s
                sig_std[k] = s_std if math.isfinite(s_std) else 1.0
                t_orig[k] = tq
    return valid, unit, dM_out, t_loc, t_base, obs, force, sig, sig_std, t_orig


@njit(cache=True)
def moment_from_q(
    uv: np.ndarray,
    L: np.ndarray,
    c: int,
    dM_c: np.ndarray,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """:func:`moment_solve` with the frames up to unit c computed here (one call per tick)."""
    n = uv.shape[0]
    frames = np.zeros((n + 1, 4, 4))
    for a in range(4):
        frames[0, a, a] = 1.0
    T_i = np.empty((4, 4))
    for i in range(c + 1):
        unit_transform_uv(uv[i, 0], uv[i, 1], L[i], T_i)
        compose(frames[i], T_i, frames[i + 1])
    return moment_solve(frames, uv, L, c, dM_c, form, nodes, weights)
