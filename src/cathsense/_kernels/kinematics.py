"""Compiled kernels for constant-curvature kinematics in the pair (u, v) = (β cos α, β sin α).

One unit in (u, v), with x = β² = u² + v²:
    R = I + f2(x)·[ω]× + f1(x)·[ω]×²,  ω = (−v, u, 0)       (Rodrigues)
    p = L·(f1(x)·u, f1(x)·v, f2(x))
where f2 = sin β / β and f1 = (1 − cos β)/β². Both are entire functions of x,
so the β → 0 limit is smooth; near 0 their Taylor series replace the closed forms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_SERIES_BELOW = 1e-2  # x = β²: below this the 5-term series is exact to ~1e-17


@njit(cache=True, fastmath=False)
def shape_functions(x: float) -> tuple[float, float, float, float]:
    """f1, f2 and their derivatives d/dx at x = β²."""
    if x < _SERIES_BELOW:
        f2 = 1.0 - x / 6.0 + x * x / 120.0 - x**3 / 5040.0 + x**4 / 362880.0
        f1 = 0.5 - x / 24.0 + x * x / 720.0 - x**3 / 40320.0 + x**4 / 3628800.0
        df2 = -1.0 / 6.0 + x / 60.0 - x * x / 1680.0 + x**3 / 90720.0 - x**4 / 7983360.0
        df1 = -1.0 / 24.0 + x / 360.0 - x * x / 13440.0 + x**3 / 907200.0 - x**4 / 95800320.0
        return f1, f2, df1, df2
    b = math.sqrt(x)
    s = math.sin(b)
    c = math.cos(b)
    f2 = s / b
    f1 = (1.0 - c) / x
    df2 = (b * c - s) / (2.0 * x * b)
    df1 = (b * s - 2.0 * (1.0 - c)) / (2.0 * x * x)
    return f1, f2, df1, df2


@njit(cache=True)
def unit_transform_uv(u: float, v: float, L: float, out: np.ndarray) -> None:
    """Write T_prev_i (4, 4) of one unit into ``out``."""
    x = u * u + v * v
    f1, f2, _, _ = shape_functions(x)
    # [ω]× with ω = (−v, u, 0); [ω]×² = ωωᵀ − x·I
    out[0, 0] = 1.0 + f1 * (v * v - x)
    out[0, 1] = f1 * (-v * u)
    out[0, 2] = f2 * u
    out[1, 0] = f1 * (-u * v)
    out[1, 1] = 1.0 + f1 * (u * u - x)
    out[1, 2] = f2 * v
    out[2, 0] = -f2 * u
    out[2, 1] = -f2 * v
    out[2, 2] = 1.0 - f1 * x
    out[0, 3] = L * f1 * u
    out[1, 3] = L * f1 * v
    out[2, 3] = L * f2
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def compose(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A·B for homogeneous (4, 4) transforms (last row fixed)."""
    for r in range(3):
        a0 = A[r, 0]
        a1 = A[r, 1]
        a2 = A[r, 2]
        for c in range(3):
            out[r, c] = a0 * B[0, c] + a1 * B[1, c] + a2 * B[2, c]
        out[r, 3] = a0 * B[0, 3] + a1 * B[1, 3] + a2 * B[2, 3] + A[r, 3]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def forward_uv(uv: np.ndarray, L: np.ndarray, T_0: np.ndarray) -> np.ndarray:
    """Frames T_0_i for i = 0…N.

    uv: (B, N, 2); L: (N,); T_0: (4, 4) base pose. Returns (B, N + 1, 4, 4).
    """
    B = uv.shape[0]
    N = uv.shape[1]
    out = np.empty((B, N + 1, 4, 4))
    T_i = np.empty((4, 4))
    for b in range(B):
        out[b, 0] = T_0
        for i in range(N):
            unit_transform_uv(uv[b, i, 0], uv[b, i, 1], L[i], T_i)
            compose(out[b, i], T_i, out[b, i + 1])
    return out


@njit(cache=True)
def unit_transform_derivs(
    u: float, v: float, L: float, dT_du: np.ndarray, dT_dv: np.ndarray
) -> None:
    """∂T_prev_i/∂u and ∂T_prev_i/∂v (each (4, 4), last row zero)."""
    x = u * u + v * v
    f1, f2, df1, df2 = shape_functions(x)
    # d/du of f(x) = f'(x)·2u
    for k in range(2):
        if k == 0:
            d = dT_du
            a = 2.0 * u
            # ∂(entries)/∂u, treating f as constant
            e00, e01, e02 = -2.0 * u, -v, 1.0  # (v²−x) → −2u; (−vu) → −v; u → 1
            e10, e11, e12 = -v, 0.0, 0.0  # (−uv) → −v; (u²−x) → 0 (=−v²); v → 0
            e20, e21, e22 = -1.0, 0.0, -2.0 * u
            p0, p1, p2 = 1.0, 0.0, 0.0
        else:
            d = dT_dv
            a = 2.0 * v
            e00, e01, e02 = 0.0, -u, 0.0  # (v²−x) = −u² → 0
            e10, e11, e12 = -u, -2.0 * v, 1.0  # (u²−x) = −v² → −2v
            e20, e21, e22 = 0.0, -1.0, -2.0 * v
            p0, p1, p2 = 0.0, 1.0, 0.0
        g1 = df1 * a
        g2 = df2 * a
        d[0, 0] = g1 * (v * v - x) + f1 * e00
        d[0, 1] = g1 * (-v * u) + f1 * e01
        d[0, 2] = g2 * u + f2 * e02
        d[1, 0] = g1 * (-u * v) + f1 * e10
        d[1, 1] = g1 * (u * u - x) + f1 * e11
        d[1, 2] = g2 * v + f2 * e12
        d[2, 0] = -g2 * u + f2 * e20
        d[2, 1] = -g2 * v + f2 * e21
        d[2, 2] = -g1 * x + f1 * e22
        d[0, 3] = L * (g1 * u + f1 * p0)
        d[1, 3] = L * (g1 * v + f1 * p1)
        d[2, 3] = L * (g2 + 0.0 * p2)
        for c in range(4):
            d[3, c] = 0.0


@njit(cache=True)
def forward_q(q: np.ndarray, L: np.ndarray, T_0: np.ndarray) -> np.ndarray:
    """As :func:`forward_uv` but from (α, β): q (B, N, 2) → (B, N + 1, 4, 4)."""
    B = q.shape[0]
    N = q.shape[1]
    out = np.empty((B, N + 1, 4, 4))
    T_i = np.empty((4, 4))
    for b in range(B):
        out[b, 0] = T_0
        for i in range(N):
            a = q[b, i, 0]
            beta = q[b, i, 1]
            unit_transform_uv(beta * math.cos(a), beta * math.sin(a), L[i], T_i)
            compose(out[b, i], T_i, out[b, i + 1])
    return out


@njit(cache=True)
def arc_poses(
    T_0_prev: np.ndarray, alpha: float, beta: float, L: float, sigma: np.ndarray
) -> np.ndarray:
    """Poses (M, 4, 4) in {0} at arc fractions ``sigma`` (M,) of one unit whose base frame
    is ``T_0_prev``: the sub-arc of fraction σ is the same arc with β and L scaled by σ."""
    M = sigma.shape[0]
    out = np.empty((M, 4, 4))
    T_s = np.empty((4, 4))
    u = beta * math.cos(alpha)
    v = beta * math.sin(alpha)
    for m in range(M):
        s = sigma[m]
        unit_transform_uv(s * u, s * v, s * L, T_s)
        compose(T_0_prev, T_s, out[m])
    return out
