"""Numba kernels that build and use a tracked hypothesis' Jacobian without a worker.

:mod:`._track_kernels` takes the steps; here:

- :func:`build_slice`: the forward-difference Jacobian ∂R/∂z and ∂R/∂x (:func:`fd_column`),
  J's LU and S = −J⁻¹ ∂R/∂x, in bounded slices (a budget of residual evaluations per
  call), at a base point copied when the build starts (:func:`build_start`), so that a
  rebuild is spread over ticks instead of running beside them (:func:`refresh`: all at
  once);
- :func:`onset_factor`: at a contact's onset, the Jacobian of the residual at zero load
  (exact there, and sparse: the bending and twist stiffnesses, the cables' moments and
  the held curvature), factorised at once, so that the first tick already steps on the
  rod model while the full Jacobian is built;
- :func:`converge`: the offline loop (steps until the rod model's least-squares solution,
  Jacobians rebuilt as the load drifts), in one call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense.estimation import _track_kernels as tk

# one residual evaluation costs about as much as this many multiply-adds of the LU
LU_UNIT = 10000.0

# build progress, prog[0]: the phase; prog[1]: the next column or pivot
PH_IDLE = 0
PH_R0 = 1
PH_COLUMNS = 2
PH_LU = 3
PH_S = 4
PH_DONE = 5

# converge's result codes
CV_OK = 0
CV_FAIL = 1
CV_SLOW = 2

# converge's end: the last round's steps moved the load by less than this fraction of
# its scale from where S was refined (the solution then within ~1e-4 of it: at 1e-6 as
# close as a cold start's, at 1.6–2× the cost per sample; without this test, on the
# Cosserat press, σ of a point force stopped up to 0.3 short on 44 % of samples)
CV_MOVED = 1e-3

# converge's state, st: [have_J, stale, age, Jacobians built]
ST_HAVE, ST_STALE, ST_AGE, ST_BUILT = 0, 1, 2, 3


# The load scales' floors (xscale_of): below them the rod's answer is close to linear in
# the load, so a change there is no "jump" that needs a Jacobian built in the tick. At
# 1e-5 N·m / 1e-3 N a light touch's tick-to-tick noise (0.3–0.5 N·mm on the moment) was
# one: in the loop's press-and-release 10 % of ticks rebuilt a Jacobian (~1 ms each).
MOMENT_FLOOR_NM = 5e-3
FORCE_FLOOR_N = 0.2


@njit(cache=True)
def fd_column(z, x, k, kind, c, n_el, args, zscale, xscale, r0, F, Nm, Rn, pn, rp):  # type: ignore[no-untyped-def]
    """Column k of [∂R/∂z, ∂R/∂x] at (z, x) by a forward difference (step 1e-7 of zscale,
    or for k ≥ n of xscale; σ's backward where it would pass 1) into rp (n,); r0 (n,) the
    residual there, args the sample's (frames, uv, L, el_unit, el_h, unit_first, K, tau, b,
    ld_node, hold). z and x are restored."""
    n = z.size
    if k < n:
        v, j, h = z, k, 1e-7 * zscale[k]
    else:
        v, j, h = x, k - n, 1e-7 * xscale[k - n]
        if kind == tk.KIND_FORCE and j == 2 and x[2] + h > 1.0:
            h = -h
    frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold = args
    old = v[j]
    v[j] = old + h
    tk.hyp_residual(
        z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node,
        hold, F, Nm, Rn, pn, rp,
    )  # fmt: skip
    v[j] = old
    for a in range(n):
        rp[a] = (rp[a] - r0[a]) / h


@njit(cache=True, nogil=True)
def build_start(z, x, el_h, frames, uv, b, tau, bz, bx, bh, bframes, buv, bb, btau, prog):  # type: ignore[no-untyped-def]
    """Copy the state (z (n,), x (p,), el_h (ne,)) and the sample (frames (N+1, 4, 4), uv,
    b (N, 2), tau (N,)) as the build's base point; the build starts."""
    bz[:] = z
    bx[:] = x
    bh[:] = el_h
    bframes[:] = frames
    buv[:] = uv
    bb[:] = b
    btau[:] = tau
    prog[0] = PH_R0
    prog[1] = 0


@njit(cache=True, nogil=True)
def build_slice(  # type: ignore[no-untyped-def]
    bz, bx, kind, c, n_el, bframes, buv, L, el_unit, bh, unit_first, K, btau, bb, ld_node, hold,
    zscale, bxs, J, Rx, r0, piv, S, prog, budget,
):  # fmt: skip
    """Advance the build at the base point (bz, bx, …) by about ``budget`` residual
    evaluations (an LU pivot step of order m counts m²/LU_UNIT): the columns of J (n, n)
    and Rx (n, p) by forward differences (steps 1e-7 of zscale, bxs), J's LU in place with
    pivots piv (n,), then S (n, p). prog (2,) int64 holds the progress.

    Returns 1 when the build is complete, 0 while it goes on, −1 where J is not finite or
    singular (the build is then idle).
    """
    n, p = bz.size, bx.size
    ne = bh.size
    F = np.empty((1, 3))
    Nm = np.empty((1, 3))
    Rn = np.empty((ne + 1, 3, 3))
    pn = np.empty((ne + 1, 3))
    rp = np.empty(n)
    args = (bframes, buv, L, el_unit, bh, unit_first, K, btau, bb, ld_node, hold)
    used = 0.0
    while used < budget:
        ph = prog[0]
        if ph == PH_R0:
            tk.hyp_residual(bz, bx, kind, c, n_el, *args, F, Nm, Rn, pn, r0)
            prog[0], prog[1] = PH_COLUMNS, 0
            used += 1.0
        elif ph == PH_COLUMNS:
            k = prog[1]
            fd_column(bz, bx, k, kind, c, n_el, args, zscale, bxs, r0, F, Nm, Rn, pn, rp)
            if k < n:
                J[:, k] = rp
            else:
                Rx[:, k - n] = rp
            used += 1.0
            prog[1] = k + 1
            if k + 1 == n + p:
                if kind == tk.KIND_FORCE:
                    tk._set_h(kind, c, n_el, L, bx[2], bh)
                if not (np.all(np.isfinite(J)) and np.all(np.isfinite(Rx))):
                    prog[0] = PH_IDLE
                    return -1
                prog[0], prog[1] = PH_LU, 0
        elif ph == PH_LU:
            k = prog[1]
            if not tk.lu_step(J, piv, k):
                prog[0] = PH_IDLE
                return -1
            used += (n - k) * (n - k) / LU_UNIT
            prog[1] = k + 1
            if k + 1 == n:
                prog[0] = PH_S
        elif ph == PH_S:
            col = np.empty(n)
            for j in range(p):
                for a in range(n):
                    col[a] = -Rx[a, j]
                tk.lu_solve(J, piv, col)
                for a in range(n):
                    S[a, j] = col[a]
            prog[0] = PH_DONE
            if not np.all(np.isfinite(S)):
                prog[0] = PH_IDLE
                return -1
            return 1
        else:
            return 1 if ph == PH_DONE else 0
    return 0


@njit(cache=True, nogil=True)
def refresh(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    zscale, xscale, LU, piv, S,
):  # fmt: skip
    """Forward-difference ∂R/∂z and ∂R/∂x at (z, x): J's LU (n, n) and pivots (n,), and
    S = −J⁻¹ ∂R/∂x (n, p), at once (:func:`build_slice` without a budget).

    Returns False where the Jacobian is not finite or singular (the caller falls back).
    """
    prog = np.array([PH_R0, 0], dtype=np.int64)
    Rx = np.empty((z.size, x.size))
    r0 = np.empty(z.size)
    done = build_slice(
        z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node,
        hold, zscale, xscale, LU, Rx, r0, piv, S, prog, math.inf,
    )  # fmt: skip
    return done == 1


@njit(cache=True, nogil=True)
def onset_factor(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    xscale, LU, piv, S,
):  # fmt: skip
    """The residual's Jacobian ∂R/∂z at zero load (exact there, whatever z: the loads'
    moment is what depends on the shape), its LU into LU (n, n), piv (n,), and
    S = −J⁻¹ ∂R/∂x (n, p) with ∂R/∂x by forward differences at (z, x). Cables held
    (hold 0) only. Returns False where singular or not finite."""
    n, p = z.size, x.size
    ne = el_h.size
    N = L.size
    off = 3 * ne
    for a in range(n):
        for k in range(n):
            LU[a, k] = 0.0
    for e in range(ne):
        i = el_unit[e]
        LU[3 * e, 3 * e] = K[i, 0]
        LU[3 * e + 1, 3 * e + 1] = K[i, 1]
        LU[3 * e + 2, 3 * e + 2] = K[i, 2] + tau[i]
        LU[3 * e, off + 2 * i] = -1.0
        LU[3 * e + 1, off + 2 * i + 1] = -1.0
    for i in range(N):
        e0, e1 = unit_first[i], unit_first[i + 1]
        Li = 0.0
        for e in range(e0, e1):
            Li += el_h[e]
        sc = K[i, 0] / Li
        for e in range(e0, e1):
            LU[off + 2 * i, 3 * e] = el_h[e] * sc
            LU[off + 2 * i + 1, 3 * e + 1] = el_h[e] * sc
    if not tk.lu_factor(LU, piv):
        return False
    F = np.empty((1, 3))
    Nm = np.empty((1, 3))
    Rn = np.empty((ne + 1, 3, 3))
    pn = np.empty((ne + 1, 3))
    r0 = np.empty(n)
    rp = np.empty(n)
    args = (frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold)
    tk.hyp_residual(z, x, kind, c, n_el, *args, F, Nm, Rn, pn, r0)
    for j in range(p):
        fd_column(z, x, n + j, kind, c, n_el, args, xscale, xscale, r0, F, Nm, Rn, pn, rp)
        for a in range(n):
            rp[a] = -rp[a]
        tk.lu_solve(LU, piv, rp)
        for a in range(n):
            S[a, j] = rp[a]
    if kind == tk.KIND_FORCE:
        tk._set_h(kind, c, n_el, L, x[2], el_h)
    return bool(np.all(np.isfinite(S)))


@njit(cache=True)
def xscale_of(kind, x, out):  # type: ignore[no-untyped-def]
    """The load parameters' scale (p,): |force| or |moment| (floored), and 1 for σ."""
    if kind == tk.KIND_MOMENT:
        s = max(math.hypot(x[0], x[1]), MOMENT_FLOOR_NM)
        out[0] = s
        out[1] = s
    else:
        s = max(math.hypot(x[0], x[1]), FORCE_FLOOR_N)
        out[0] = s
        out[1] = s
        out[2] = 1.0


@njit(cache=True, nogil=True)
def converge(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    LU, piv, S, dM, w, free, zscale, q, q_J, x_J, st, max_age, drift, warm, torque, force,
    info,
):  # fmt: skip
    """Steps until the step is below 1e-10 of the unknowns' scale with S current at the
    solution (to 1e-5): the rod model's least-squares solution. The Jacobian (LU, piv, S)
    is rebuilt where it is missing, stale, ``max_age`` steps old, or built 30 mrad of q
    (q_J (N, 2)) or ``drift`` of the load (x_J (p,)) away; st (4,) int64 is
    [have_J, stale, age, Jacobians built]. Far from the solution (a cold start) one step at
    a time, so that the Jacobian follows the state; near it (or ``warm``: from the last
    sample's solution), chord steps.

    Returns CV_OK, CV_FAIL (no solution in the model's range, or a Jacobian that is not
    finite) or CV_SLOW (not converged in 60 rounds); torque, force, info as
    :func:`._track_kernels.track`.
    """
    p = x.size
    xs = np.empty(p)
    x_round = np.empty(p)
    z_round = np.empty(z.size)
    x_last = np.empty(p)  # the last round's start and its move (scaled): the secant
    d_last = np.empty(p)
    d = np.empty(p)
    have_last = False
    moved_last = math.inf
    big = 0.0 if warm else math.inf
    for _ in range(60):
        xscale_of(kind, x, xs)
        x_round[:] = x
        z_round[:] = z
        rebuild = st[ST_HAVE] == 0 or st[ST_STALE] != 0 or st[ST_AGE] >= max_age
        if not rebuild:
            for i in range(q.shape[0]):
                for a in range(2):
                    rebuild |= abs(q[i, a] - q_J[i, a]) > 0.03
            for j in range(p):
                rebuild |= abs(x[j] - x_J[j]) / xs[j] > drift
        if rebuild:
            ok = refresh(
                z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b,
                ld_node, hold, zscale, xs, LU, piv, S,
            )  # fmt: skip
            if not ok:
                st[ST_HAVE] = 0
                return CV_FAIL
            st[ST_HAVE], st[ST_STALE], st[ST_AGE] = 1, 0, 0
            st[ST_BUILT] += 1
            q_J[:] = q
            x_J[:] = x
        st[ST_AGE] += 1
        near = big < 1e-3
        # a round on a fresh sample moves x, so another follows on S refined there: its
        # steps stop at 1e-7 (the last round's at 1e-10)
        tol = 1e-10 if moved_last < 10.0 * CV_MOVED else 1e-7
        change = tk.refine_sensitivity(
            z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node,
            hold, LU, piv, S, xs, 3 if near else 1, 1e-5,
        )  # fmt: skip
        if not math.isfinite(change):
            return CV_FAIL
        status = tk.track(
            z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node,
            hold, LU, piv, S, dM, w, free, zscale, xs, 40 if near else 1, tol, torque,
            force, info,
        )  # fmt: skip
        if status == tk.ST_FAIL:
            st[ST_HAVE] = 0
            return CV_FAIL
        st[ST_STALE] = 1 if status == tk.ST_STALE else 0
        big = info[3]
        # S was refined where this round began: the solution only where the round's steps
        # left x there (a chord step's fixed point is exact only on an S current at it)
        moved = 0.0
        for j in range(p):
            moved = max(moved, abs(x[j] - x_round[j]) / xs[j])
        if big < 1e-10 and change < 1e-5 and moved < CV_MOVED:
            return CV_OK
        moved_last = moved
        if near and change > 1e-2:
            st[ST_STALE] = 1  # the sensitivity converges slowly on this LU: a new one
        _damp(z, x, z_round, x_round, x_last, d_last, d, xs, have_last, kind, c, n_el, L, el_h)
        have_last = True
    return CV_SLOW


@njit(cache=True, nogil=True)
def _damp(z, x, z_round, x_round, x_last, d_last, d, xs, have_last, kind, c, n_el, L, el_h):  # type: ignore[no-untyped-def]
    """A round of steps maps its start (z_round, x_round) to its end Φ: where the misfit
    is large (a hypothesis far from the data) Φ' ≈ −0.8, and the rounds oscillate and
    converge slowly. The move is damped to ω = 1/(1 − Φ') (damping only: ω ≤ 1), Φ' − 1
    from the secant of this round's and the last one's moves (x_last, d_last (p,), scaled
    by xs, kept for the next round)."""
    p = x.size
    for j in range(p):
        d[j] = (x[j] - x_round[j]) / xs[j]
    om = 1.0
    if have_last:
        num = den = 0.0
        for j in range(p):
            dx = (x_round[j] - x_last[j]) / xs[j]
            num += (d[j] - d_last[j]) * dx
            den += dx * dx
        if den > 0.0 and num < -den:
            om = max(-den / num, 0.1)
    x_last[:] = x_round
    d_last[:] = d
    if om < 1.0:
        for j in range(p):
            x[j] = x_round[j] + om * (x[j] - x_round[j])
        for a in range(z.size):
            z[a] = z_round[a] + om * (z[a] - z_round[a])
        if kind == tk.KIND_FORCE:
            tk._set_h(kind, c, n_el, L, x[2], el_h)


# tick's result beside _track_kernels' ST_OK, ST_STALE, ST_FAIL: the step was undone
TK_UNDONE = 3
# |R| (moments, N·m) below which a step that raised it is no divergence: from a state
# converged to |R| ~ 1e-17 a step on a refined S lands at ~1e-7 (0.1 µN·m, far below the
# 0.3 N·mm of issue 15's bound), and at 1e-9 that undid it and built a Jacobian in the
# tick every REFINE_EVERY ticks of a steady hold
R_FLOOR_NM = 1e-6
# a step that moves the load by this fraction of its scale follows a jump in the data
# (at 0.2, σ's 0.14 jumps on the Cosserat plant's press went unfollowed); up to
# JUMP_ROUNDS rounds while a round moves it by JUMP_AGAIN
JUMP_FRACTION = 0.1
JUMP_ROUNDS = 3
JUMP_AGAIN = 0.02


@njit(cache=True, nogil=True)
def _refine_then_steps(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    LU, piv, S, dM, w, free, zscale, xs, refine, n_steps, torque, force, info,
):  # fmt: skip
    """With ``refine`` one pass of :func:`._track_kernels.refine_sensitivity` (S brought to
    the state), then ``n_steps`` steps of :func:`._track_kernels.track` (writes torque,
    force, info); its status, ST_FAIL also where S is not finite."""
    if refine:
        change = tk.refine_sensitivity(
            z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b,
            ld_node, hold, LU, piv, S, xs, 1, 0.0,
        )  # fmt: skip
        if not math.isfinite(change):
            return tk.ST_FAIL
    return tk.track(
        z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node,
        hold, LU, piv, S, dM, w, free, zscale, xs, n_steps, 1e-9, torque, force, info,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def tick(  # type: ignore[no-untyped-def]
    z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node, hold,
    LU, piv, S, dM, w, free, zscale, refine, follow_jump, undo, torque, force, info,
):  # fmt: skip
    """The loop's step of one hypothesis, in place: S brought to the state (one pass of
    :func:`._track_kernels.refine_sensitivity`) if ``refine``, then one step
    (:func:`._track_kernels.track`, which writes torque, force, info). With ``undo``
    the state and S are restored where the step more than doubled |R|. Where (with
    ``follow_jump``) the step moved the load by JUMP_FRACTION of its scale, S is brought
    to the new state and two more steps follow (up to JUMP_ROUNDS rounds), restored as
    well (with ``undo``) if |R| then ends above twice its start. Without ``undo``: on a
    Jacobian just built at the state, where a large load step may raise |R| first.

    Returns ST_OK, ST_STALE (the step contracted |R| by less than 4×), ST_FAIL (not
    finite, or outside the model's range) or TK_UNDONE.
    """
    p = x.size
    xs = np.empty(p)
    xscale_of(kind, x, xs)
    z0 = z.copy()
    x0 = x.copy()
    S0 = S.copy()
    status = _refine_then_steps(
        z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b, ld_node,
        hold, LU, piv, S, dM, w, free, zscale, xs, refine, 1, torque, force, info,
    )  # fmt: skip
    if status == tk.ST_FAIL:
        return status
    r_first = info[7]
    jumped = False
    if follow_jump and not (undo and info[2] > 2.0 * r_first + R_FLOOR_NM):
        for j in range(p):
            jumped |= abs(x[j] - x0[j]) / xs[j] > JUMP_FRACTION
    rounds = 0
    z_round, x_round = z0.copy(), x0.copy()  # the secant damping's rounds (_damp)
    x_last, d_last, d = np.empty(p), np.empty(p), np.empty(p)
    if jumped:
        _damp(z, x, z_round, x_round, x_last, d_last, d, xs, False, kind, c, n_el, L, el_h)
    while jumped:
        # the data jumped (the load moved by a tenth of its scale in one sample, as when
        # a plant's answer or a drive observer's estimate steps): S brought to the new
        # state and two more steps on the same LU, ~0.1 ms, rather than a Jacobian built
        # in the tick (~1 ms; on the loop's Cosserat plant that was 1 tick in 5); again
        # while a round still moves the load by JUMP_AGAIN (a chord step's fixed point is
        # the solution only on an S current at it: σ of a point force, weakly determined,
        # stopped up to 0.06 short after one round)
        xscale_of(kind, x, xs)
        x_round[:] = x
        z_round[:] = z
        status = _refine_then_steps(
            z, x, kind, c, n_el, frames, uv, L, el_unit, el_h, unit_first, K, tau, b,
            ld_node, hold, LU, piv, S, dM, w, free, zscale, xs, True, 2, torque, force, info,
        )  # fmt: skip
        if status == tk.ST_FAIL:
            return status
        info[7] = r_first
        rounds += 1
        jumped = False
        if rounds < JUMP_ROUNDS:
            for j in range(p):
                jumped |= abs(x[j] - x_round[j]) / xs[j] > JUMP_AGAIN
        if jumped:
            _damp(z, x, z_round, x_round, x_last, d_last, d, xs, True, kind, c, n_el, L, el_h)
    if undo and info[2] > 2.0 * r_first + R_FLOOR_NM:
        z[:] = z0
        x[:] = x0
        S[:] = S0
        if kind == tk.KIND_FORCE:
            tk._set_h(kind, c, n_el, L, x[2], el_h)
        return TK_UNDONE
    return status


@njit(cache=True)
def moved(q, q_J, x, x_J, kind, drift):  # type: ignore[no-untyped-def]
    """q (N, 2) 30 mrad from q_J, or the load x (p,) ``drift`` of its scale from x_J."""
    far = False
    for i in range(q.shape[0]):
        for a in range(2):
            far |= abs(q[i, a] - q_J[i, a]) > 0.03
    xs = np.empty(x.size)
    xscale_of(kind, x, xs)
    for j in range(x.size):
        far |= abs(x[j] - x_J[j]) / xs[j] > drift
    return far
