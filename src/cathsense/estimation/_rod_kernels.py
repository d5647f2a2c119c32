"""Numba kernels of the estimator's rod model (:mod:`cathsense.estimation.rod_model`).

A Kirchhoff rod (inextensible, unshearable) with piecewise-constant strain: element e
has a constant curvature-and-twist vector u_e (3,) in its material frame, so its
pose is the exact exponential of (u_e, e_z) over its length h_e. Unknowns
z = [u_0 … u_(ne−1) (3 each), λ_0 … λ_(N−1) (2 each)]: λ_i is the bending moment
the cables crossing unit i carry, in the material frame (PHYSICS.md §4: Σ_{k≥i} M_k).

Residual (N·m), element e of unit i, averaged over the element (2-point Gauss):

    K_i ⊙ u_e + (0, 0, τ_i u_e,z) − (λ_i, 0) − ⟨R(s)ᵀ m_ext(s)⟩_e = 0

with m_ext(s) the moment about p(s) of every load distal of s, and τ_i = Σ T r² the
torsional stiffening of the tensioned cables made helical by a twist. Then two hold
equations per unit, scaled by K_i/L_i:

- hold 0 (cables held: what a position-controlled robot holds): Σ_e h_e u_e,⊥ = b_i,
  the integrated material curvature that the cable lengths fix (PHYSICS.md §2);
- hold 1 (end disk held): the end-disk z-axis seen from the base disk is (α_i, β_i).

b_i = β_i (−sin α_i, cos α_i). Loads act at element ends (the mesh puts a node there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GP0 = 0.5 - 0.5 / math.sqrt(3.0)
GP1 = 0.5 + 0.5 / math.sqrt(3.0)


@njit(cache=True)
def exp_pose(u0, u1, u2, t, R, p):  # type: ignore[no-untyped-def]
    """Pose (R (3, 3), p (3,)) after arc length t at constant strain u, unit tangent e_z."""
    w0, w1, w2 = u0 * t, u1 * t, u2 * t
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-8:  # series: sin θ/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³
        a = 1.0 - th2 / 6.0 + th2 * th2 / 120.0
        b = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
        c = 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0
    else:
        th = math.sqrt(th2)
        s, co = math.sin(th), math.cos(th)
        a = s / th
        b = (1.0 - co) / th2
        c = (th - s) / (th2 * th)
    # R = I + a W + b W², W² = w wᵀ − θ² I
    R[0, 0] = 1.0 + b * (w0 * w0 - th2)
    R[1, 1] = 1.0 + b * (w1 * w1 - th2)
    R[2, 2] = 1.0 + b * (w2 * w2 - th2)
    R[0, 1] = -a * w2 + b * w0 * w1
    R[1, 0] = a * w2 + b * w0 * w1
    R[0, 2] = a * w1 + b * w0 * w2
    R[2, 0] = -a * w1 + b * w0 * w2
    R[1, 2] = -a * w0 + b * w1 * w2
    R[2, 1] = a * w0 + b * w1 * w2
    # p = t (I + b W + c W²) e_z
    p[0] = t * (b * w1 + c * w0 * w2)
    p[1] = t * (-b * w0 + c * w1 * w2)
    p[2] = t * (1.0 + c * (w2 * w2 - th2))


@njit(cache=True)
def nodes(z, el_h, Rn, pn):  # type: ignore[no-untyped-def]
    """Poses of every element boundary: Rn (ne+1, 3, 3), pn (ne+1, 3), from the base."""
    ne = el_h.size
    Re = np.empty((3, 3))
    pe = np.empty(3)
    Rn[0] = np.eye(3)
    pn[0] = 0.0
    for e in range(ne):
        exp_pose(z[3 * e], z[3 * e + 1], z[3 * e + 2], el_h[e], Re, pe)
        for a in range(3):
            pn[e + 1, a] = (
                pn[e, a] + Rn[e, a, 0] * pe[0] + Rn[e, a, 1] * pe[1] + Rn[e, a, 2] * pe[2]
            )
            for c in range(3):
                Rn[e + 1, a, c] = (
                    Rn[e, a, 0] * Re[0, c] + Rn[e, a, 1] * Re[1, c] + Rn[e, a, 2] * Re[2, c]
                )


@njit(cache=True)
def residual(  # type: ignore[no-untyped-def]
    z, el_unit, el_h, unit_first, K, tau, b, ld_node, ld_F, ld_N, hold, Rn, pn, out
):
    """The model's residual (see the module docstring) into out (3·ne + 2·N,)."""
    ne = el_h.size
    N = K.shape[0]
    nodes(z, el_h, Rn, pn)
    Rx = np.empty((3, 3))
    px = np.empty(3)
    for e in range(ne):
        u0, u1, u2 = z[3 * e], z[3 * e + 1], z[3 * e + 2]
        a0 = a1 = a2 = 0.0
        for g in range(2):
            frac = GP0 if g == 0 else GP1
            exp_pose(u0, u1, u2, frac * el_h[e], Rx, px)
            # the Gauss point's pose: R_g = R_e·Rx, p_g = p_e + R_e·px
            pg0 = pn[e, 0] + Rn[e, 0, 0] * px[0] + Rn[e, 0, 1] * px[1] + Rn[e, 0, 2] * px[2]
            pg1 = pn[e, 1] + Rn[e, 1, 0] * px[0] + Rn[e, 1, 1] * px[1] + Rn[e, 1, 2] * px[2]
            pg2 = pn[e, 2] + Rn[e, 2, 0] * px[0] + Rn[e, 2, 1] * px[1] + Rn[e, 2, 2] * px[2]
            m0 = m1 = m2 = 0.0
            for k in range(ld_node.size):
                if ld_node[k] <= e:
                    continue
                n = ld_node[k]
                d0, d1, d2 = pn[n, 0] - pg0, pn[n, 1] - pg1, pn[n, 2] - pg2
                f0, f1, f2 = ld_F[k, 0], ld_F[k, 1], ld_F[k, 2]
                m0 += d1 * f2 - d2 * f1 + ld_N[k, 0]
                m1 += d2 * f0 - d0 * f2 + ld_N[k, 1]
                m2 += d0 * f1 - d1 * f0 + ld_N[k, 2]
            # R_gᵀ m = Rxᵀ (R_eᵀ m)
            q0 = Rn[e, 0, 0] * m0 + Rn[e, 1, 0] * m1 + Rn[e, 2, 0] * m2
            q1 = Rn[e, 0, 1] * m0 + Rn[e, 1, 1] * m1 + Rn[e, 2, 1] * m2
            q2 = Rn[e, 0, 2] * m0 + Rn[e, 1, 2] * m1 + Rn[e, 2, 2] * m2
            a0 += 0.5 * (Rx[0, 0] * q0 + Rx[1, 0] * q1 + Rx[2, 0] * q2)
            a1 += 0.5 * (Rx[0, 1] * q0 + Rx[1, 1] * q1 + Rx[2, 1] * q2)
            a2 += 0.5 * (Rx[0, 2] * q0 + Rx[1, 2] * q1 + Rx[2, 2] * q2)
        i = el_unit[e]
        lam0 = z[3 * ne + 2 * i]
        lam1 = z[3 * ne + 2 * i + 1]
        out[3 * e] = K[i, 0] * u0 - lam0 - a0
        out[3 * e + 1] = K[i, 1] * u1 - lam1 - a1
        out[3 * e + 2] = (K[i, 2] + tau[i]) * u2 - a2
    off = 3 * ne
    for i in range(N):
        e0, e1 = unit_first[i], unit_first[i + 1]
        L = 0.0
        for e in range(e0, e1):
            L += el_h[e]
        sc = K[i, 0] / L
        if hold == 0:
            s0 = s1 = 0.0
            for e in range(e0, e1):
                s0 += el_h[e] * z[3 * e]
                s1 += el_h[e] * z[3 * e + 1]
            out[off + 2 * i] = (s0 - b[i, 0]) * sc
            out[off + 2 * i + 1] = (s1 - b[i, 1]) * sc
        else:
            zx = zy = zz = 0.0
            for a in range(3):
                zx += Rn[e0, a, 0] * Rn[e1, a, 2]
                zy += Rn[e0, a, 1] * Rn[e1, a, 2]
                zz += Rn[e0, a, 2] * Rn[e1, a, 2]
            sb = math.sqrt(zx * zx + zy * zy)
            beta = math.atan2(sb, zz)
            f = 1.0 + beta * beta / 6.0 if sb < 1e-9 else beta / sb
            # (u, v) = β (cos α, sin α) = (b_1, −b_0)
            out[off + 2 * i] = (f * zx - b[i, 1]) * sc
            out[off + 2 * i + 1] = (f * zy + b[i, 0]) * sc


@njit(cache=True)
def newton(  # type: ignore[no-untyped-def]
    z, scale, el_unit, el_h, unit_first, K, tau, b, ld_node, ld_F, ld_N, hold, max_iter, tol,
    Jinv, have_J,
):  # fmt: skip
    """Solve residual(z) = 0 in place by damped Newton (forward-difference Jacobian).

    scale (n,): each unknown's natural size (steps and the stopping test are relative to
    it). Jinv (n, n): the inverse Jacobian, reused when ``have_J`` (a chord step from the
    last solve's, which suits warm starts: a solve near the last one then costs a few
    residuals instead of n per pass) and rebuilt when it stops contracting; on return it
    holds the last one built. Returns the pass count, or −1 when it did not converge.
    """
    n = z.size
    ne = el_h.size
    Rn = np.empty((ne + 1, 3, 3))
    pn = np.empty((ne + 1, 3))
    r = np.empty(n)
    rp = np.empty(n)
    J = np.empty((n, n))
    zt = np.empty(n)
    step = np.empty(n)
    residual(z, el_unit, el_h, unit_first, K, tau, b, ld_node, ld_F, ld_N, hold, Rn, pn, r)
    norm = np.sum(r * r)
    fresh = not have_J
    it = 0
    while it < max_iter:
        built = False
        if fresh:
            for k in range(n):
                h = 1e-7 * scale[k]
                old = z[k]
                z[k] = old + h
                residual(
                    z, el_unit, el_h, unit_first, K, tau, b, ld_node, ld_F, ld_N, hold, Rn, pn, rp
                )
                z[k] = old
                for a in range(n):
                    J[a, k] = (rp[a] - r[a]) / h
            Jinv[:, :] = np.linalg.inv(J)
            fresh, built = False, True
        for a in range(n):
            acc = 0.0
            for k in range(n):
                acc -= Jinv[a, k] * r[k]
            step[a] = acc
        t = 1.0
        for _ in range(12):  # backtrack until the residual falls
            for k in range(n):
                zt[k] = z[k] + t * step[k]
            residual(
                zt, el_unit, el_h, unit_first, K, tau, b, ld_node, ld_F, ld_N, hold, Rn, pn, rp
            )
            nt = np.sum(rp * rp)
            if nt < norm or t < 1e-3 or not built:
                break
            t *= 0.5
        if not built and not nt < norm:
            fresh = True  # a stale Jacobian that does not descend: rebuild, same pass
            continue
        it += 1
        big = 0.0
        for k in range(n):
            big = max(big, abs(t * step[k]) / scale[k])
            z[k] = zt[k]
            r[k] = rp[k]
        if nt > 0.01 * norm:
            fresh = True  # contracting too slowly for a chord step: a new Jacobian next
        norm = nt
        if big < tol:
            return it
    return -1


@njit(cache=True)
def load_points(z, el_h, ld_node):  # type: ignore[no-untyped-def]
    """Positions (nl, 3) of the loads and the unit-boundary poses are read from the nodes."""
    ne = el_h.size
    Rn = np.empty((ne + 1, 3, 3))
    pn = np.empty((ne + 1, 3))
    nodes(z, el_h, Rn, pn)
    out = np.empty((ld_node.size, 3))
    for k in range(ld_node.size):
        out[k] = pn[ld_node[k]]
    return out, Rn, pn
