"""Compiled kernels: the moment of a point load as the cables of each unit read it.

For a point load (F, N in frame {0}) at arc fraction σ of unit c, the quantity

    Q_i = (1/L_i) ∫_unit i [R(s)ᵀ ((p_c − p(s)) × F + N)]_⊥ ds      (mean form, eq. 17)
    Q_i = [R_0_(i−1)ᵀ ((p_c − o_(i−1)) × F + N)]_⊥                  (base form, article)

is linear in (F, N): Q = G_F·F + G_N·N, with G_F, G_N of shape (N, 2, 3). Only
units i ≤ c see the load. The mean-form integral is split at the load point and
done by Gauss–Legendre quadrature; on a constant-curvature arc the integrand is
trigonometric in s, so a dozen nodes reach machine precision.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cathsense._kernels.kinematics import compose, unit_transform_uv

FORM_MEAN = 0
FORM_BASE = 1


@njit(cache=True)
def point_pose(
    frames: np.ndarray, uv: np.ndarray, L: np.ndarray, c: int, sigma: float, out: np.ndarray
) -> None:
    """Pose (4, 4) in frame {0} of the cross-section at fraction σ of unit c."""
    T_sub = np.empty((4, 4))
    unit_transform_uv(sigma * uv[c, 0], sigma * uv[c, 1], sigma * L[c], T_sub)
    compose(frames[c], T_sub, out)


@njit(cache=True)
def load_sensitivity(
    frames: np.ndarray,
    uv: np.ndarray,
    L: np.ndarray,
    c: int,
    sigma: float,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """G_F, G_N (N, 2, 3) of Q for a load at fraction σ of unit c (0-based).

    frames: (N + 1, 4, 4) from forward kinematics; uv: (N, 2); L: (N,);
    nodes, weights: Gauss–Legendre rule on [0, 1].
    """
    n_units = uv.shape[0]
    GF = np.zeros((n_units, 2, 3))
    GN = np.zeros((n_units, 2, 3))
    T_c = np.empty((4, 4))
    point_pose(frames, uv, L, c, sigma, T_c)
    pc0 = T_c[0, 3]
    pc1 = T_c[1, 3]
    pc2 = T_c[2, 3]
    T_s = np.empty((4, 4))
    T_sub = np.empty((4, 4))
    for i in range(c + 1):
        if form == FORM_BASE:
            n_nodes = 1
            frac = 1.0
        else:
            n_nodes = nodes.shape[0]
            frac = sigma if i == c else 1.0
        for k in range(n_nodes):
            if form == FORM_BASE:
                for a in range(4):
                    for b in range(4):
                        T_s[a, b] = frames[i, a, b]
                w = 1.0
            else:
                tau = nodes[k] * frac
                unit_transform_uv(tau * uv[i, 0], tau * uv[i, 1], tau * L[i], T_sub)
                compose(frames[i], T_sub, T_s)
                w = weights[k] * frac
            a0 = pc0 - T_s[0, 3]
            a1 = pc1 - T_s[1, 3]
            a2 = pc2 - T_s[2, 3]
            for r in range(2):
                x0 = T_s[0, r]
                x1 = T_s[1, r]
                x2 = T_s[2, r]
                # row r of Rᵀ[a]× is (R[:, r] × a)ᵀ
                GF[i, r, 0] += w * (x1 * a2 - x2 * a1)
                GF[i, r, 1] += w * (x2 * a0 - x0 * a2)
                GF[i, r, 2] += w * (x0 * a1 - x1 * a0)
                GN[i, r, 0] += w * x0
                GN[i, r, 1] += w * x1
                GN[i, r, 2] += w * x2
    return GF, GN


@njit(cache=True)
def load_moments_kernel(
    frames: np.ndarray,
    uv: np.ndarray,
    L: np.ndarray,
    units: np.ndarray,
    sigmas: np.ndarray,
    forces: np.ndarray,
    moments: np.ndarray,
    form: int,
    nodes: np.ndarray,
    weights: np.ndarray,
) -> np.ndarray:
    """Q (N, 2) summed over loads given as units (M,), sigmas (M,), forces, moments (M, 3)."""
    n_units = uv.shape[0]
    Q = np.zeros((n_units, 2))
    for m in range(units.shape[0]):
        GF, GN = load_sensitivity(frames, uv, L, units[m], sigmas[m], form, nodes, weights)
        for i in range(n_units):
            for r in range(2):
                acc = 0.0
                for j in range(3):
                    acc += GF[i, r, j] * forces[m, j] + GN[i, r, j] * moments[m, j]
                Q[i, r] += acc
    return Q
