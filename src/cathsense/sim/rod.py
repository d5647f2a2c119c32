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
the strains u, v solved by fixed-point iteration, contraction ≈ Σ T r² / (G J) ≪ 1):

    K_bt (u − u*) = Rᵀm − Σ T_j r_j × τ_j,   K_se (v − v*) = Rᵀn − Σ T_j τ_j,
    τ_j = (v + u × r_j) / |v + u × r_j|      (cable tangent in the material frame)

with u* = 0, v* = e_z, r_j the guide-hole position in the material frame (fixed: the disks are
clamped on the backbone, so cables follow its twist).

Obstacles are rows of ``obs`` (n_obs, 12): [type, k, eps, mu, c(3), e(3), radius, rod_radius]
with type 0 plane (c on it, e the unit normal towards the free side), 1 sphere (centre c), 2
cylinder wall (axis through c along unit e, the rod inside). The contact force per length is
k·pen_s(δ) along the surface normal, pen_s a C¹ smoothed penetration (quadratic below eps).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NB = 18  # size of the mechanical part of the state


@njit(cache=True)
def solve_uv(mh0, mh1, mh2, nh0, nh1, nh2, kbt, kse, rm, T, unit, uv):  # type: ignore[no-untyped-def]
    """Strains (u, v) in the material frame from the composite wrench (material frame).

    mh, nh: the composite moment and force in the material frame;
    kbt, kse: (3,) diagonal stiffnesses of this unit; rm: (N, 3, 3) hole positions;
    T: (N, 3) tensions; unit: 0-based unit index (cables of units ≥ unit are active);
    uv: (6,) initial guess, overwritten with the solution. Returns the iteration count.
    """
    nunits = T.shape[0]
    u0, u1, u2, v0, v1, v2 = uv[0], uv[1], uv[2], uv[3], uv[4], uv[5]
    it = 0
    for it in range(80):  # noqa: B007
        smx = smy = smz = snx = sny = snz = 0.0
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
                s = t / math.sqrt(wx * wx + wy * wy + wz * wz)
                tx = wx * s
                ty = wy * s
                tz = wz * s
                snx += tx
                sny += ty
                snz += tz
                smx += ry * tz - rz * ty
                smy += rz * tx - rx * tz
                smz += rx * ty - ry * tx
        n0 = (mh0 - smx) / kbt[0]
        n1 = (mh1 - smy) / kbt[1]
        n2 = (mh2 - smz) / kbt[2]
        n3 = (nh0 - snx) / kse[0]
        n4 = (nh1 - sny) / kse[1]
        n5 = 1.0 + (nh2 - snz) / kse[2]
        du = max(abs(n0 - u0), abs(n1 - u1), abs(n2 - u2))
        dv = max(abs(n3 - v0), abs(n4 - v1), abs(n5 - v2))
        umag = abs(n0) + abs(n1) + abs(n2)
        u0, u1, u2, v0, v1, v2 = n0, n1, n2, n3, n4, n5
        if du <= 1e-14 * (umag + 1.0) and dv <= 3e-16:
            break
    uv[0], uv[1], uv[2], uv[3], uv[4], uv[5] = u0, u1, u2, v0, v1, v2
    return it + 1


@njit(cache=True)
def _pen(d, eps):  # type: ignore[no-untyped-def]
    """C¹ smoothed penetration of a signed distance d (negative inside)."""
    x = -d
    if x <= 0.0:
        return 0.0
    if x < eps:
        return 0.5 * x * x / eps
    return x - 0.5 * eps


@njit(cache=True)
def contact_force(px, py, pz, obs, out):  # type: ignore[no-untyped-def]
    """Total obstacle force per length (N/m) at centreline point p into out (3,)."""
    out[0] = out[1] = out[2] = 0.0
    for o in range(obs.shape[0]):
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
                continue
            d = rho - rad - a
            nx, ny, nz = dx / rho, dy / rho, dz / rho
        else:
            along = dx * ex + dy * ey + dz * ez
            qx = dx - along * ex
            qy = dy - along * ey
            qz = dz - along * ez
            rho = math.sqrt(qx * qx + qy * qy + qz * qz)
            if rho == 0.0:
                continue
            d = rad - a - rho
            nx, ny, nz = -qx / rho, -qy / rho, -qz / rho
        f = k * _pen(d, eps)
        out[0] += f * nx
        out[1] += f * ny
        out[2] += f * nz


@njit(cache=True)
def rhs(y, unit, kbt, kse, rm, T, fd, obs, uv, dy, fc):  # type: ignore[no-untyped-def]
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
def rk4_step(y, h, unit, kbt, kse, rm, T, fd, obs, uv, out, work):  # type: ignore[no-untyped-def]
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
def apply_loads(y, node, lnode, lloc, lflt):  # type: ignore[no-untyped-def]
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
def integrate(y0, s_nodes, step_unit, kbt, kse, rm, T, fd, obs, lnode, lloc, lflt, Y):  # type: ignore[no-untyped-def]
    """Shoot from the base: Y (K+1, ns) receives the state after the loads at each node.

    kbt, kse: (N, 3) per unit. Returns nothing; Y[-1] is the tip state after tip loads.
    """
    K = step_unit.shape[0]
    y = y0.copy()
    apply_loads(y, 0, lnode, lloc, lflt)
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
        Y[k + 1] = y
