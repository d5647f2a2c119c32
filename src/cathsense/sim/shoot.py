"""Numba shooting residuals of the three holds and their finite-difference Jacobian.

Unknowns x (scaled, dimensionless): base composite force n(0)/fs (3), moment m(0)/(fs·Lt) (3),
then per hold:

- mode 0 ``tensions``: nothing more (tensions given);
- mode 1 ``joints``: each unit's driving moment M_i/(fs·Lt) (2 per unit); tensions follow
  from PHYSICS.md §3's inverse with the pretension policy (slackest cable at t_min) or, where
  ``cm[i]`` is finite, a given common mode Σ_j T_ij = cm[i];
- mode 2 ``motors``: every tension T_ij/fs (3 per unit).

Residual (scaled): tip composite force/fs and moment/(fs·Lt) (must vanish: free end), then
mode 1: the extracted (u_i, v_i) minus the target (rad); mode 2: per cable, by its friction
state (cathsense.sim.friction). The cable is two segments of uniform tension: inside the robot
(path ℓ_ij, tension T, which loads the rod) and the motor side (routed length ℓ_routed, tension
T_m), with the capstan friction lumped between them. Sliding: T_m = T·exp(±μ_k Θ) and the two
unstretched lengths ℓ_routed/(1 + T_m/EA) + ℓ_ij/(1 + T/EA) add up to ℓ_free; stuck (no slip):
the unstretched length inside, λ, is held, T = EA·(ℓ_ij − λ)/λ; all in tension units over fs
(μ_k = 0: exactly the frictionless T − EA·(ℓ_routed + ℓ_ij − ℓ_free)/ℓ_free).

Packed parameters: ``up`` (N, 10) per unit [kbt(3), kse(3), r, cm, L, 0]; ``phi`` (N, 3);
``mot`` (N, 3, 4) [free length at zero motor angle minus drum pull, friction state
(+1 sliding towards the motor, −1 away, 0 stuck), held unstretched length inside the robot
(stuck), shaft wrap angle]; ``sc``
(6,) [fs, Lt, t_min, EA, routed length, kinetic friction coefficient μ_k].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense.sim.disks import integrate_disks
from cathsense.sim.rod import NB, integrate
from cathsense.util.types import FloatArray, IntArray


@njit(cache=True)
def tensions_from_x(
    x: FloatArray, mode: int, up: FloatArray, phi: FloatArray, Tg: FloatArray, sc: FloatArray,
) -> FloatArray:  # fmt: skip
    """Cable tensions (N, 3) implied by the unknowns x of the given hold."""
    N = up.shape[0]
    fs, Lt, tmin = sc[0], sc[1], sc[2]
    if mode == 0:
        return Tg.copy()
    T = np.empty((N, 3))
    if mode == 2:
        for i in range(N):
            for j in range(3):
                T[i, j] = x[6 + 3 * i + j] * fs
        return T
    for i in range(N):
        mx = x[6 + 2 * i] * fs * Lt
        my = x[7 + 2 * i] * fs * Lt
        r = up[i, 6]
        bmin = 1e300
        for j in range(3):
            b = 2.0 / (3.0 * r) * (-mx * math.sin(phi[i, j]) + my * math.cos(phi[i, j]))
            T[i, j] = b
            bmin = min(bmin, b)
        pre = tmin - bmin if math.isnan(up[i, 7]) else up[i, 7] / 3.0
        for j in range(3):
            T[i, j] += pre
    return T


@njit(cache=True)
def joint_uv(Ra: FloatArray, Rb: FloatArray, out: FloatArray, o: int) -> None:
    """(u, v) of the end-disk z-axis of Rb seen in frame Ra (row-major 9-vectors) → out[o:o+2]."""
    zx = Ra[0] * Rb[2] + Ra[3] * Rb[5] + Ra[6] * Rb[8]
    zy = Ra[1] * Rb[2] + Ra[4] * Rb[5] + Ra[7] * Rb[8]
    zz = Ra[2] * Rb[2] + Ra[5] * Rb[5] + Ra[8] * Rb[8]
    sb = math.sqrt(zx * zx + zy * zy)
    beta = math.atan2(sb, zz)
    # β / sin β, smooth through β = 0 (the pair (u, v) is the singularity-free joint variable)
    f = 1.0 + beta * beta / 6.0 if sb < 1e-8 else beta / (sb / math.sqrt(sb * sb + zz * zz))
    nz = math.sqrt(sb * sb + zz * zz)
    out[o] = f * zx / nz
    out[o + 1] = f * zy / nz


@njit(cache=True)
def residual(
    x: FloatArray, mode: int, up: FloatArray, phi: FloatArray, rm: FloatArray, Tg: FloatArray,
    target: FloatArray, mot: FloatArray, sc: FloatArray, s_nodes: FloatArray, step_unit: IntArray,
    bnode: IntArray, dnode: IntArray, fd: FloatArray, obs: FloatArray, lnode: IntArray,
    lloc: IntArray, lflt: FloatArray, fric: FloatArray, Y: FloatArray, res: FloatArray,
) -> None:  # fmt: skip
    """Scaled shooting residual into res; Y (K+1, ns) receives the shot states.

    dnode: the guide-disk nodes of the discrete tendon path (empty: continuous path);
    fric (K+1, 4) obstacle friction anchors and weights (cathsense.sim.rod; empty: none, and
    the continuous path only)."""
    N = up.shape[0]
    fs, Lt = sc[0], sc[1]
    T = tensions_from_x(x, mode, up, phi, Tg, sc)
    ns = Y.shape[1]
    y0 = np.zeros(ns)
    y0[3] = y0[7] = y0[11] = 1.0
    for a in range(3):
        y0[12 + a] = x[a] * fs
        y0[15 + a] = x[3 + a] * fs * Lt
    if dnode.shape[0] > 0:
        integrate_disks(y0, s_nodes, step_unit, dnode, up[:, 0:3], up[:, 3:6], rm, T, fd, obs,
                        lnode, lloc, lflt, Y)  # fmt: skip
    else:
        integrate(y0, s_nodes, step_unit, up[:, 0:3], up[:, 3:6], rm, T, fd, obs, lnode, lloc,
                  lflt, fric, Y)  # fmt: skip
    tip = Y[Y.shape[0] - 1]
    for a in range(3):
        res[a] = tip[12 + a] / fs
        res[3 + a] = tip[15 + a] / (fs * Lt)
    if mode == 1:
        uvb = np.empty(2 * N)
        for i in range(N):
            joint_uv(Y[bnode[i], 3:12], Y[bnode[i + 1], 3:12], uvb, 2 * i)
            res[6 + 2 * i] = uvb[2 * i] - target[i, 0]
            res[7 + 2 * i] = uvb[2 * i + 1] - target[i, 1]
    elif mode == 2:
        EA, routed, muk = sc[3], sc[4], sc[5]
        wrap = np.zeros(N + 1)  # Σ_{k≤i} β_k, the cable's turning angle in the robot
        if muk > 0.0:
            uvb = np.empty(2)
            for i in range(N):
                joint_uv(Y[bnode[i], 3:12], Y[bnode[i + 1], 3:12], uvb, 0)
                wrap[i + 1] = wrap[i] + math.sqrt(uvb[0] * uvb[0] + uvb[1] * uvb[1])
        for i in range(N):
            for j in range(3):
                free = mot[i, j, 0]
                path = tip[NB + 3 * i + j]
                m = mot[i, j, 1]
                if m == 0.0:  # stuck: no slip, the unstretched length inside is held
                    lam = mot[i, j, 2]
                    res[6 + 3 * i + j] = (T[i, j] - EA * (path - lam) / lam) / fs
                elif muk > 0.0:  # sliding: two segments at T and T·e^(±μ_k Θ), total free
                    tm = T[i, j] * math.exp(m * muk * (mot[i, j, 3] + wrap[i + 1]))
                    unstretched = routed / (1.0 + tm / EA) + path / (1.0 + T[i, j] / EA)
                    res[6 + 3 * i + j] = EA * (free - unstretched) / (free * fs)
                else:  # frictionless: one uniform tension
                    tel = EA * (routed + path - free) / free
                    res[6 + 3 * i + j] = (T[i, j] - tel) / fs


@njit(cache=True)
def jacobian(
    x: FloatArray, mode: int, up: FloatArray, phi: FloatArray, rm: FloatArray, Tg: FloatArray,
    target: FloatArray, mot: FloatArray, sc: FloatArray, s_nodes: FloatArray, step_unit: IntArray,
    bnode: IntArray, dnode: IntArray, fd: FloatArray, obs: FloatArray, lnode: IntArray,
    lloc: IntArray, lflt: FloatArray, fric: FloatArray, Y: FloatArray, central: bool, h: float,
) -> FloatArray:  # fmt: skip
    """Finite-difference Jacobian of ``residual`` in x (scaled, so one step size h fits all)."""
    n = x.shape[0]
    J = np.empty((n, n))
    r0 = np.empty(n)
    r1 = np.empty(n)
    if not central:
        residual(x, mode, up, phi, rm, Tg, target, mot, sc, s_nodes, step_unit, bnode, dnode, fd,
                 obs, lnode, lloc, lflt, fric, Y, r0)  # fmt: skip
    xp = x.copy()
    for c in range(n):
        xp[c] = x[c] + h
        residual(xp, mode, up, phi, rm, Tg, target, mot, sc, s_nodes, step_unit, bnode, dnode, fd,
                 obs, lnode, lloc, lflt, fric, Y, r1)  # fmt: skip
        if central:
            xp[c] = x[c] - h
            residual(xp, mode, up, phi, rm, Tg, target, mot, sc, s_nodes, step_unit, bnode, dnode,
                     fd, obs, lnode, lloc, lflt, fric, Y, r0)  # fmt: skip
            for a in range(n):
                J[a, c] = (r1[a] - r0[a]) / (2.0 * h)
        else:
            for a in range(n):
                J[a, c] = (r1[a] - r0[a]) / h
        xp[c] = x[c]
    return J
