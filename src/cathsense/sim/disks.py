"""Discrete-disk tendon paths: cables run as straight segments between guide disks.

``SimOptions(tendon_path="disks")``. Unit i carries ``robot.units[i].disks`` disks, evenly
spaced along it, the last one its end disk; the base of unit 1 is disk 0. A cable passes
through a point hole (r_j in the disk's material frame) of every disk of units 1…i: the disk
thickness is neglected (the hole is a point on the disk's mid-plane, so a cable cannot bend
over the hole's edges), and a disk is rigidly clamped to the backbone.

Between two disks a cable is a straight chord under constant tension T, so it loads the
backbone only at the disks (Rucker & Webster's point forces where the path changes direction,
and the termination force on the end disk). The state is still the composite wrench of
:mod:`cathsense.sim.rod`, which feels none of these internal forces. In a span the cables
crossing a section add F = Σ T d_j and, about the origin, M0 = Σ a_j × T d_j (a_j any point of
chord j). The backbone's own wrench is then n_b = n − F, m_b = m − M0 + p × F. Its
constitutive law is explicit, so no strain solve is needed.

A chord's direction depends on the pose of the span's distal disk, which is not known yet when
shooting from the base. Each span is therefore shot by a fixed point on that pose. It starts
from the previous span's relative transform, and contracts by ≈ T ℓ² / (3 E I) + T r ℓ / (2 E I)
per pass (ℓ the disk spacing; 0.04 for the article robot at β = 90°, 20 disks). It is iterated
to round-off, so the shooting residual stays a smooth function of the unknowns.

State columns [18 + 3N, 24 + 3N) of every node hold the span's (F, M0), for the outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense.sim.rod import NB, apply_loads, mechanics
from cathsense.util.types import FloatArray, IntArray


@njit(cache=True)
def rhs_free(
    y: FloatArray, kbt: FloatArray, kse: FloatArray, cres: FloatArray, fd: FloatArray,
    obs: FloatArray, dy: FloatArray, fc: FloatArray,
) -> None:  # fmt: skip
    """dy/ds inside a span: the backbone is loaded only by external loads (see module doc)."""
    R = y[3:12]
    nb0 = y[12] - cres[0]
    nb1 = y[13] - cres[1]
    nb2 = y[14] - cres[2]
    mb0 = y[15] - cres[3] + (y[1] * cres[2] - y[2] * cres[1])
    mb1 = y[16] - cres[4] + (y[2] * cres[0] - y[0] * cres[2])
    mb2 = y[17] - cres[5] + (y[0] * cres[1] - y[1] * cres[0])
    u0 = (R[0] * mb0 + R[3] * mb1 + R[6] * mb2) / kbt[0]
    u1 = (R[1] * mb0 + R[4] * mb1 + R[7] * mb2) / kbt[1]
    u2 = (R[2] * mb0 + R[5] * mb1 + R[8] * mb2) / kbt[2]
    v0 = (R[0] * nb0 + R[3] * nb1 + R[6] * nb2) / kse[0]
    v1 = (R[1] * nb0 + R[4] * nb1 + R[7] * nb2) / kse[1]
    v2 = 1.0 + (R[2] * nb0 + R[5] * nb1 + R[8] * nb2) / kse[2]
    mechanics(y, u0, u1, u2, v0, v1, v2, fd, obs, dy, fc)
    for a in range(NB, y.shape[0]):
        dy[a] = 0.0


@njit(cache=True)
def rk4_free(
    y: FloatArray, h: float, kbt: FloatArray, kse: FloatArray, cres: FloatArray, fd: FloatArray,
    obs: FloatArray, work: FloatArray,
) -> None:  # fmt: skip
    """One RK4 step of :func:`rhs_free`, in place; work (6, ns) scratch."""
    ns = y.shape[0]
    k1, k2, k3, k4, yt, fc = work[0], work[1], work[2], work[3], work[4], work[5]
    rhs_free(y, kbt, kse, cres, fd, obs, k1, fc)
    for a in range(ns):
        yt[a] = y[a] + 0.5 * h * k1[a]
    rhs_free(yt, kbt, kse, cres, fd, obs, k2, fc)
    for a in range(ns):
        yt[a] = y[a] + 0.5 * h * k2[a]
    rhs_free(yt, kbt, kse, cres, fd, obs, k3, fc)
    for a in range(ns):
        yt[a] = y[a] + h * k3[a]
    rhs_free(yt, kbt, kse, cres, fd, obs, k4, fc)
    for a in range(ns):
        y[a] += h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


@njit(cache=True)
def integrate_disks(
    y0: FloatArray, s_nodes: FloatArray, step_unit: IntArray, dnode: IntArray, kbt: FloatArray,
    kse: FloatArray, rm: FloatArray, T: FloatArray, fd: FloatArray, obs: FloatArray,
    lnode: IntArray, lloc: IntArray, lflt: FloatArray, Y: FloatArray,
) -> None:  # fmt: skip
    """Shoot from the base with straight chords between the disks at nodes ``dnode``.

    Same contract as :func:`cathsense.sim.rod.integrate`. A span whose fixed point fails to
    converge poisons the state with NaN, which the Newton line search rejects.
    """
    N = T.shape[0]
    ns = y0.shape[0]
    off = NB + 3 * N  # the (F, M0) columns
    y = y0.copy()
    apply_loads(y, 0, lnode, lloc, lflt)
    Y[0] = y
    work = np.empty((6, ns))
    cres = np.zeros(6)
    pa = np.empty((N, 3, 3))  # hole positions at the span's proximal disk
    pb = np.empty((N, 3, 3))
    Rb = np.empty(9)
    prev_p = np.empty(3)
    prev_R = np.empty(9)
    for d in range(dnode.shape[0] - 1):
        a, b = dnode[d], dnode[d + 1]
        un = step_unit[a]
        ya = Y[a]
        Ra = ya[3:12]
        for i in range(un, N):
            for j in range(3):
                for c in range(3):
                    pa[i, j, c] = ya[c] + Ra[3 * c] * rm[i, j, 0] + Ra[3 * c + 1] * rm[i, j, 1] \
                        + Ra[3 * c + 2] * rm[i, j, 2]  # fmt: skip
        # predictor for the distal disk's pose: repeat the previous span's relative transform
        ell = s_nodes[b] - s_nodes[a]
        if d == 0:
            for c in range(3):
                y[c] = ya[c] + ell * Ra[3 * c + 2]
            for c in range(9):
                Rb[c] = Ra[c]
        else:
            for r in range(3):
                for c in range(3):
                    acc = 0.0  # Rb = Ra · (prev_Rᵀ Ra)
                    for k in range(3):
                        dRkc = 0.0
                        for m in range(3):
                            dRkc += prev_R[3 * m + k] * Ra[3 * m + c]
                        acc += Ra[3 * r + k] * dRkc
                    Rb[3 * r + c] = acc
            for r in range(3):
                acc = 0.0  # p_b = p_a + Ra · prev_Rᵀ (p_a − prev_p)
                for k in range(3):
                    dp = 0.0
                    for m in range(3):
                        dp += prev_R[3 * m + k] * (ya[m] - prev_p[m])
                    acc += Ra[3 * r + k] * dp
                y[r] = ya[r] + acc
        for c in range(3):
            prev_p[c] = ya[c]
        for c in range(9):
            prev_R[c] = Ra[c]
            y[3 + c] = Rb[c]
        converged = False
        last = 1e300
        for _ in range(80):
            # chords from the current guess of the distal disk (pose in y)
            for c in range(6):
                cres[c] = 0.0
            for i in range(un, N):
                for j in range(3):
                    for c in range(3):
                        pb[i, j, c] = y[c] + y[3 + 3 * c] * rm[i, j, 0] \
                            + y[4 + 3 * c] * rm[i, j, 1] + y[5 + 3 * c] * rm[i, j, 2]  # fmt: skip
                    dx = pb[i, j, 0] - pa[i, j, 0]
                    dyy = pb[i, j, 1] - pa[i, j, 1]
                    dz = pb[i, j, 2] - pa[i, j, 2]
                    s = T[i, j] / math.sqrt(dx * dx + dyy * dyy + dz * dz)
                    fx, fy, fz = dx * s, dyy * s, dz * s
                    cres[0] += fx
                    cres[1] += fy
                    cres[2] += fz
                    cres[3] += pa[i, j, 1] * fz - pa[i, j, 2] * fy
                    cres[4] += pa[i, j, 2] * fx - pa[i, j, 0] * fz
                    cres[5] += pa[i, j, 0] * fy - pa[i, j, 1] * fx
            for c in range(6):
                ya[off + c] = cres[c]
            for c in range(ns):
                y[c] = ya[c]
            for k in range(a, b):
                if k > a:
                    apply_loads(y, k, lnode, lloc, lflt)
                    Y[k] = y
                rk4_free(y, s_nodes[k + 1] - s_nodes[k], kbt[un], kse[un], cres, fd, obs, work)
            # change of the distal holes since the guess
            chg = 0.0
            for i in range(un, N):
                for j in range(3):
                    for c in range(3):
                        q = y[c] + y[3 + 3 * c] * rm[i, j, 0] + y[4 + 3 * c] * rm[i, j, 1] \
                            + y[5 + 3 * c] * rm[i, j, 2]  # fmt: skip
                        chg = max(chg, abs(q - pb[i, j, c]))
            if chg <= 1e-13 * ell or (chg >= last and chg <= 1e-11 * ell):
                converged = True
                break
            last = chg
        if not converged:
            y[12] = np.nan
        # the converged span's distal state is in y: add the chord lengths, then distal loads
        for i in range(un, N):
            for j in range(3):
                dx = pb[i, j, 0] - pa[i, j, 0]
                dyy = pb[i, j, 1] - pa[i, j, 1]
                dz = pb[i, j, 2] - pa[i, j, 2]
                y[NB + 3 * i + j] += math.sqrt(dx * dx + dyy * dyy + dz * dz)
        for c in range(6):
            y[off + c] = 0.0
        apply_loads(y, b, lnode, lloc, lflt)
        Y[b] = y
