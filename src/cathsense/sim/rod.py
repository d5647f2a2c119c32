"""Numba kernels of the Cosserat-rod statics (Rucker & Webster 2011, composite form).

State along the arc length s (reference, unstretched), all in frame {0}:

    y[0:3]   p      backbone centreline position (m)
    y[3:12]  R      material frame, row-major 3×3 (columns: x, y, z of the cross-section)
    y[12:15] n      composite internal force (N): backbone + cables crossing the section,
                    exerted by the distal part on the proximal part
    y[15:18] m      composite internal moment about p(s) (N·m), same convention
    y[18:18+3N]     path length ℓ_ij of every cable inside the robot (m), index 3i+j

Why the composite wrench: the cables are internal to "backbone + cables", so n and m obey the
plain Kirchhoff balance n' = −f, m' = −p'×n − l with only external loads, and they do not jump
where a cable terminates. The backbone's own wrench is recovered pointwise from the
constitutive law, which couples it to the cable directions (an implicit 6-vector equation for
the strains u, v solved by Newton's method, see :func:`solve_uv`):

    K_bt (u − u*) = Rᵀm − Σ T_j r_j × τ_j,   K_se (v − v*) = Rᵀn − Σ T_j τ_j,
    τ_j = (v + u × r_j) / |v + u × r_j|      (cable tangent in the material frame)

with u* = 0, v* = e_z, r_j the guide-hole position in the material frame (fixed: the disks are
clamped on the backbone, so cables follow its twist).

Obstacles are rows of ``obs`` (n_obs, 13): [type, k, eps, mu, c(3), e(3), radius, rod_radius,
slip] with type 0 plane (c on it, e the unit normal towards the free side), 1 sphere (centre c),
2 cylinder wall (axis through c along unit e, the rod inside). The contact force per length is
k·pen_s(δ) along the surface normal, pen_s a C¹ smoothed penetration (quadratic below eps).

Coulomb friction (mu > 0, see :func:`friction_force`) is lumped at the grid nodes as point
forces at the centreline: node k gets w_k·f_t(k), w_k its trapezoid weight, ``fric`` (K+1, 4)
[anchor a_k (3), w_k] (empty: frictionless, the code path of a frictionless rod unchanged).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense.util.types import FloatArray, IntArray

NB = 18  # size of the mechanical part of the state


@njit(cache=True)
def sym3_inv(
    a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """Inverse of a symmetric 3×3 matrix as its six upper entries (Cramer's rule)."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    idet = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    return c00 * idet, c01 * idet, c02 * idet, c11 * idet, c12 * idet, c22 * idet


@njit(cache=True)
def solve_uv(
    mh0: float, mh1: float, mh2: float, nh0: float, nh1: float, nh2: float, kbt: FloatArray,
    kse: FloatArray, rm: FloatArray, T: FloatArray, unit: int, uv: FloatArray,
) -> int:  # fmt: skip
    """Strains (u, v) in the material frame from the composite wrench (material frame).

    mh, nh: the composite moment and force in the material frame;
    kbt, kse: (3,) diagonal stiffnesses of this unit; rm: (N, 3, 3) hole positions;
    T: (N, 3) tensions; unit: 0-based unit index (cables of units ≥ unit are active);
    uv: (6,) initial guess, overwritten with the solution. Returns the Newton pass count.

    Newton's method on F = [K_bt u − mh + Σ T r×τ, K_se (v − e_z) − nh + Σ T τ]. With
    w = v + u×r, τ = w/|w|, P = (T/|w|)(I − ττᵀ) and a = r×τ, its Jacobian is symmetric,
        [[K_bt + Σ (T/|w|)(|r|² I − r rᵀ − a aᵀ),  Σ [r]× P], [(Σ [r]× P)ᵀ,  K_se + Σ P]],
    solved by the Schur complement on the u block. Quadratic convergence: 2–4 passes from
    the previous stage's strains (the plain fixed point contracts only by ≈ Σ T r² / (G J)).
    """
    nunits = T.shape[0]
    u0, u1, u2, v0, v1, v2 = uv[0], uv[1], uv[2], uv[3], uv[4], uv[5]
    it = 0
    for it in range(30):  # noqa: B007
        smx = smy = smz = snx = sny = snz = 0.0
        h00 = h01 = h02 = h11 = h12 = h22 = 0.0
        p00 = p01 = p02 = p11 = p12 = p22 = 0.0
        b00 = b01 = b02 = b10 = b11 = b12 = b20 = b21 = b22 = 0.0
        for i in range(unit, nunits):
            for j in range(3):
                t = T[i, j]
                if t == 0.0:
                    continue
                rx = rm[i, j, 0]
                ry = rm[i, j, 1]
                rz = rm[i, j, 2]
                wx = v0 + u1 * rz - u2 * ry
                wy = v1 + u2 * rx - u0 * rz
                wz = v2 + u0 * ry - u1 * rx
                iw = 1.0 / math.sqrt(wx * wx + wy * wy + wz * wz)
                tx = wx * iw
                ty = wy * iw
                tz = wz * iw
                ax = ry * tz - rz * ty
                ay = rz * tx - rx * tz
                az = rx * ty - ry * tx
                snx += t * tx
                sny += t * ty
                snz += t * tz
                smx += t * ax
                smy += t * ay
                smz += t * az
                c = t * iw
                r2 = rx * rx + ry * ry + rz * rz
                h00 += c * (r2 - rx * rx - ax * ax)
                h01 -= c * (rx * ry + ax * ay)
                h02 -= c * (rx * rz + ax * az)
                h11 += c * (r2 - ry * ry - ay * ay)
                h12 -= c * (ry * rz + ay * az)
                h22 += c * (r2 - rz * rz - az * az)
                p00 += c * (1.0 - tx * tx)
                p01 -= c * tx * ty
                p02 -= c * tx * tz
                p11 += c * (1.0 - ty * ty)
                p12 -= c * ty * tz
                p22 += c * (1.0 - tz * tz)
                # [r]x P = c ([r]x − a τᵀ)
                b00 -= c * ax * tx
                b01 -= c * (rz + ax * ty)
                b02 += c * (ry - ax * tz)
                b10 += c * (rz - ay * tx)
                b11 -= c * ay * ty
                b12 -= c * (rx + ay * tz)
                b20 -= c * (ry + az * tx)
                b21 += c * (rx - az * ty)
                b22 -= c * az * tz
        fu0 = kbt[0] * u0 - mh0 + smx
        fu1 = kbt[1] * u1 - mh1 + smy
        fu2 = kbt[2] * u2 - mh2 + smz
        fv0 = kse[0] * v0 - nh0 + snx
        fv1 = kse[1] * v1 - nh1 + sny
        fv2 = kse[2] * (v2 - 1.0) - nh2 + snz
        # D⁻¹ (D = K_se + Σ P), then the Schur complement S = A − B D⁻¹ Bᵀ
        d00, d01, d02, d11, d12, d22 = sym3_inv(
            kse[0] + p00, p01, p02, kse[1] + p11, p12, kse[2] + p22
        )
        # E = B D⁻¹ (3×3)
        e00 = b00 * d00 + b01 * d01 + b02 * d02
        e01 = b00 * d01 + b01 * d11 + b02 * d12
        e02 = b00 * d02 + b01 * d12 + b02 * d22
        e10 = b10 * d00 + b11 * d01 + b12 * d02
        e11 = b10 * d01 + b11 * d11 + b12 * d12
        e12 = b10 * d02 + b11 * d12 + b12 * d22
        e20 = b20 * d00 + b21 * d01 + b22 * d02
        e21 = b20 * d01 + b21 * d11 + b22 * d12
        e22 = b20 * d02 + b21 * d12 + b22 * d22
        s00, s01, s02, s11, s12, s22 = sym3_inv(
            kbt[0] + h00 - (e00 * b00 + e01 * b01 + e02 * b02),
            h01 - (e00 * b10 + e01 * b11 + e02 * b12),
            h02 - (e00 * b20 + e01 * b21 + e02 * b22),
            kbt[1] + h11 - (e10 * b10 + e11 * b11 + e12 * b12),
            h12 - (e10 * b20 + e11 * b21 + e12 * b22),
            kbt[2] + h22 - (e20 * b20 + e21 * b21 + e22 * b22),
        )
        g0 = fu0 - (e00 * fv0 + e01 * fv1 + e02 * fv2)
        g1 = fu1 - (e10 * fv0 + e11 * fv1 + e12 * fv2)
        g2 = fu2 - (e20 * fv0 + e21 * fv1 + e22 * fv2)
        du0 = s00 * g0 + s01 * g1 + s02 * g2
        du1 = s01 * g0 + s11 * g1 + s12 * g2
        du2 = s02 * g0 + s12 * g1 + s22 * g2
        # dv = D⁻¹ (fv − Bᵀ du)
        q0 = fv0 - (b00 * du0 + b10 * du1 + b20 * du2)
        q1 = fv1 - (b01 * du0 + b11 * du1 + b21 * du2)
        q2 = fv2 - (b02 * du0 + b12 * du1 + b22 * du2)
        dv0 = d00 * q0 + d01 * q1 + d02 * q2
        dv1 = d01 * q0 + d11 * q1 + d12 * q2
        dv2 = d02 * q0 + d12 * q1 + d22 * q2
        u0 -= du0
        u1 -= du1
        u2 -= du2
        v0 -= dv0
        v1 -= dv1
        v2 -= dv2
        # quadratic convergence: the error left after a step of relative size 1e-8 is ~1e-16
        umag = abs(u0) + abs(u1) + abs(u2) + 1.0
        du = max(abs(du0), abs(du1), abs(du2))
        dv = max(abs(dv0), abs(dv1), abs(dv2))
        if du <= 1e-8 * umag and dv <= 1e-11:
            break
    uv[0], uv[1], uv[2], uv[3], uv[4], uv[5] = u0, u1, u2, v0, v1, v2
    return it + 1


@njit(cache=True)
def _pen(d: float, eps: float) -> float:
    """C¹ smoothed penetration of a signed distance d (negative inside)."""
    x = -d
    if x <= 0.0:
        return 0.0
    if x < eps:
        return 0.5 * x * x / eps
    return x - 0.5 * eps


@njit(cache=True)
def contact_normal(
    px: float, py: float, pz: float, obs: FloatArray, o: int,
) -> tuple[float, float, float, float]:  # fmt: skip
    """(f, nx, ny, nz): obstacle o's normal force per length f >= 0 (N/m) at centreline point
    p and the unit direction n it pushes in (f = 0 where n is undefined)."""
    typ = int(obs[o, 0])
    k = obs[o, 1]
    eps = obs[o, 2]
    dx = px - obs[o, 4]
    dy = py - obs[o, 5]
    dz = pz - obs[o, 6]
    ex, ey, ez = obs[o, 7], obs[o, 8], obs[o, 9]
    rad = obs[o, 10]
    a = obs[o, 11]
    if typ == 0:
        d = dx * ex + dy * ey + dz * ez - a
        nx, ny, nz = ex, ey, ez
    elif typ == 1:
        rho = math.sqrt(dx * dx + dy * dy + dz * dz)
        if rho == 0.0:
            return 0.0, 0.0, 0.0, 0.0
        d = rho - rad - a
        nx, ny, nz = dx / rho, dy / rho, dz / rho
    else:
        along = dx * ex + dy * ey + dz * ez
        qx = dx - along * ex
        qy = dy - along * ey
        qz = dz - along * ez
        rho = math.sqrt(qx * qx + qy * qy + qz * qz)
        if rho == 0.0:
            return 0.0, 0.0, 0.0, 0.0
        d = rad - a - rho
        nx, ny, nz = -qx / rho, -qy / rho, -qz / rho
    return k * _pen(d, eps), nx, ny, nz


@njit(cache=True)
def contact_force(px: float, py: float, pz: float, obs: FloatArray, out: FloatArray) -> None:
    """Total obstacle normal force per length (N/m) at centreline point p into out (3,)."""
    out[0] = out[1] = out[2] = 0.0
    for o in range(obs.shape[0]):
        f, nx, ny, nz = contact_normal(px, py, pz, obs, o)
        out[0] += f * nx
        out[1] += f * ny
        out[2] += f * nz


@njit(cache=True)
def friction_force(
    px: float, py: float, pz: float, ax: float, ay: float, az: float, w: float, obs: FloatArray,
    o: int, out: FloatArray,
) -> float:  # fmt: skip
    """Friction point force (N) of obstacle o on a node at p with anchor a and weight w (m),
    into out (3,); returns the normal force w·f_n (N) it is bounded by (times μ).

    Regularised elastic–plastic Coulomb law on the tangential lag δ = (p − a) − ((p − a)·n) n:
    F_t = −μ w f_n φ(|δ|/δ_s) δ/|δ|, φ(x) = x (2 − x) for x < 1, else 1. It is C¹, linear
    (slope 2 μ f_n/δ_s) for |δ| ≪ δ_s (stick), and exactly μ w f_n once |δ| ≥ δ_s (slip).
    """
    out[0] = out[1] = out[2] = 0.0
    mu = obs[o, 3]
    if mu == 0.0:
        return 0.0
    f, nx, ny, nz = contact_normal(px, py, pz, obs, o)
    if f == 0.0:
        return 0.0
    slip = obs[o, 12]
    dx = px - ax
    dy = py - ay
    dz = pz - az
    dn = dx * nx + dy * ny + dz * nz
    dx -= dn * nx
    dy -= dn * ny
    dz -= dn * nz
    lag = math.sqrt(dx * dx + dy * dy + dz * dz)
    # φ(x)/|δ|, finite at δ = 0 (the stick stiffness)
    g = (2.0 - lag / slip) / slip if lag < slip else 1.0 / lag
    c = -mu * w * f * g
    out[0] = c * dx
    out[1] = c * dy
    out[2] = c * dz
    return w * f


@njit(cache=True)
def apply_friction(
    y: FloatArray, node: int, fric: FloatArray, obs: FloatArray, fc: FloatArray,
) -> None:  # fmt: skip
    """The friction point forces of every obstacle at grid node ``node`` (in place, like a
    point load: the composite force drops by them; at the centreline, so no moment)."""
    for o in range(obs.shape[0]):
        friction_force(y[0], y[1], y[2], fric[node, 0], fric[node, 1], fric[node, 2],
                       fric[node, 3], obs, o, fc)  # fmt: skip
        y[12] -= fc[0]
        y[13] -= fc[1]
        y[14] -= fc[2]


@njit(cache=True)
def mechanics(
    y: FloatArray, u0: float, u1: float, u2: float, v0: float, v1: float, v2: float, fd: FloatArray,
    obs: FloatArray, dy: FloatArray, fc: FloatArray,
) -> None:  # fmt: skip
    """dy[0:18] from the strains (u, v): kinematics and the composite balance (external loads:
    distributed dead load fd (3,) N/m and the obstacles); fc (3,) scratch."""
    R = y[3:12]
    # p' = R v
    for a in range(3):
        dy[a] = R[3 * a] * v0 + R[3 * a + 1] * v1 + R[3 * a + 2] * v2
    # R' = R [u]x : column c' = R (u × e_c)
    for a in range(3):
        r0, r1, r2 = R[3 * a], R[3 * a + 1], R[3 * a + 2]
        dy[3 + 3 * a] = r1 * u2 - r2 * u1
        dy[3 + 3 * a + 1] = r2 * u0 - r0 * u2
        dy[3 + 3 * a + 2] = r0 * u1 - r1 * u0
    fx, fy, fz = fd[0], fd[1], fd[2]
    if obs.shape[0] > 0:
        contact_force(y[0], y[1], y[2], obs, fc)
        fx += fc[0]
        fy += fc[1]
        fz += fc[2]
    dy[12] = -fx
    dy[13] = -fy
    dy[14] = -fz
    px, py, pz = dy[0], dy[1], dy[2]
    dy[15] = -(py * y[14] - pz * y[13])
    dy[16] = -(pz * y[12] - px * y[14])
    dy[17] = -(px * y[13] - py * y[12])


@njit(cache=True)
def rhs(
    y: FloatArray, unit: int, kbt: FloatArray, kse: FloatArray, rm: FloatArray, T: FloatArray,
    fd: FloatArray, obs: FloatArray, uv: FloatArray, dy: FloatArray, fc: FloatArray,
) -> None:  # fmt: skip
    """dy/ds of the state (see module docstring); uv (6,) is the warm guess, updated;
    fc (3,) scratch."""
    R = y[3:12]
    solve_uv(
        R[0] * y[15] + R[3] * y[16] + R[6] * y[17],
        R[1] * y[15] + R[4] * y[16] + R[7] * y[17],
        R[2] * y[15] + R[5] * y[16] + R[8] * y[17],
        R[0] * y[12] + R[3] * y[13] + R[6] * y[14],
        R[1] * y[12] + R[4] * y[13] + R[7] * y[14],
        R[2] * y[12] + R[5] * y[13] + R[8] * y[14],
        kbt, kse, rm, T, unit, uv,
    )  # fmt: skip
    u0, u1, u2, v0, v1, v2 = uv[0], uv[1], uv[2], uv[3], uv[4], uv[5]
    mechanics(y, u0, u1, u2, v0, v1, v2, fd, obs, dy, fc)
    nunits = T.shape[0]
    for i in range(nunits):
        for j in range(3):
            idx = NB + 3 * i + j
            if i < unit:
                dy[idx] = 0.0
                continue
            rx, ry, rz = rm[i, j, 0], rm[i, j, 1], rm[i, j, 2]
            wx = v0 + u1 * rz - u2 * ry
            wy = v1 + u2 * rx - u0 * rz
            wz = v2 + u0 * ry - u1 * rx
            dy[idx] = math.sqrt(wx * wx + wy * wy + wz * wz)


@njit(cache=True)
def rk4_step(
    y: FloatArray, h: float, unit: int, kbt: FloatArray, kse: FloatArray, rm: FloatArray,
    T: FloatArray, fd: FloatArray, obs: FloatArray, uv: FloatArray, out: FloatArray,
    work: FloatArray,
) -> None:  # fmt: skip
    """One classical RK4 step of length h from y into out; work (6, ns) scratch."""
    ns = y.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    yt = work[4]
    fc = work[5]
    rhs(y, unit, kbt, kse, rm, T, fd, obs, uv, k1, fc)
    for a in range(ns):
        yt[a] = y[a] + 0.5 * h * k1[a]
    rhs(yt, unit, kbt, kse, rm, T, fd, obs, uv, k2, fc)
    for a in range(ns):
        yt[a] = y[a] + 0.5 * h * k2[a]
    rhs(yt, unit, kbt, kse, rm, T, fd, obs, uv, k3, fc)
    for a in range(ns):
        yt[a] = y[a] + h * k3[a]
    rhs(yt, unit, kbt, kse, rm, T, fd, obs, uv, k4, fc)
    for a in range(ns):
        out[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


@njit(cache=True)
def apply_loads(
    y: FloatArray, node: int, lnode: IntArray, lloc: IntArray, lflt: FloatArray,
) -> None:  # fmt: skip
    """Point loads at grid node ``node``: the composite wrench drops by the load (in place).

    lnode (nl,) node index, lloc (nl,) 1 if (F, N) are in the local material frame,
    lflt (nl, 6) force (N) and moment (N·m).
    """
    for q in range(lnode.shape[0]):
        if lnode[q] != node:
            continue
        F = lflt[q, 0:3]
        M = lflt[q, 3:6]
        for a in range(3):
            if lloc[q] == 1:
                fa = y[3 + 3 * a] * F[0] + y[4 + 3 * a] * F[1] + y[5 + 3 * a] * F[2]
                ma = y[3 + 3 * a] * M[0] + y[4 + 3 * a] * M[1] + y[5 + 3 * a] * M[2]
            else:
                fa = F[a]
                ma = M[a]
            y[12 + a] -= fa
            y[15 + a] -= ma


@njit(cache=True)
def integrate(
    y0: FloatArray, s_nodes: FloatArray, step_unit: IntArray, kbt: FloatArray, kse: FloatArray,
    rm: FloatArray, T: FloatArray, fd: FloatArray, obs: FloatArray, lnode: IntArray, lloc: IntArray,
    lflt: FloatArray, fric: FloatArray, Y: FloatArray,
) -> None:  # fmt: skip
    """Shoot from the base: Y (K+1, ns) receives the state after the loads at each node.

    kbt, kse: (N, 3) per unit; fric (K+1, 4) or (0, 4): obstacle friction (module docstring).
    Returns nothing; Y[-1] is the tip state after tip loads.
    """
    K = step_unit.shape[0]
    y = y0.copy()
    friction = fric.shape[0] > 0
    fc = np.empty(3)
    apply_loads(y, 0, lnode, lloc, lflt)
    if friction:
        apply_friction(y, 0, fric, obs, fc)
    Y[0] = y
    uv = np.zeros(6)
    uv[5] = 1.0
    out = np.empty(y.shape[0])
    work = np.empty((6, y.shape[0]))
    for k in range(K):
        un = step_unit[k]
        h = s_nodes[k + 1] - s_nodes[k]
        rk4_step(y, h, un, kbt[un], kse[un], rm, T, fd, obs, uv, out, work)
        y[:] = out
        apply_loads(y, k + 1, lnode, lloc, lflt)
        if friction:
            apply_friction(y, k + 1, fric, obs, fc)
        Y[k + 1] = y
