"""Tip Jacobians, analytic, in (u, v) and in (α, β)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cathsense._kernels import kinematics as _kernels
from cathsense.kinematics.forward import forward_uv, uv_from_q
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


def _unit_derivs(uv: FloatArray, L: FloatArray) -> FloatArray:
    """∂T_prev_i/∂(u_i, v_i); uv (B, N, 2) → (B, N, 2, 4, 4)."""
    B, N, _ = uv.shape
    out = np.empty((B, N, 2, 4, 4))
    for b in range(B):
        for i in range(N):
            _kernels.unit_transform_derivs(
                uv[b, i, 0], uv[b, i, 1], L[i], out[b, i, 0], out[b, i, 1]
            )
    return out


def jacobian_uv(robot: Robot, uv: ArrayLike) -> FloatArray:
    """Geometric tip Jacobian with respect to (u_1, v_1, …, u_N, v_N).

    Rows: tip linear velocity (3) then angular velocity (3), both in frame {0}.
    uv: (..., N, 2). Returns (..., 6, 2N).
    """
    uv = np.asarray(uv, dtype=float)
    lead = uv.shape[:-2]
    flat = np.ascontiguousarray(uv.reshape(-1, robot.n_units, 2))
    frames = forward_uv(robot, flat)  # (B, N+1, 4, 4)
    dT = _unit_derivs(flat, robot.lengths)
    T_0N = frames[:, -1]
    # T_i→N = T_0_i⁻¹ · T_0_N, computed for rigid transforms without a general inverse
    R_0i = frames[:, 1:, :3, :3]
    p_0i = frames[:, 1:, :3, 3]
    R_iN = np.einsum("bnji,bjk->bnik", R_0i, T_0N[:, :3, :3])
    p_iN = np.einsum("bnji,bnj->bni", R_0i, T_0N[:, None, :3, 3] - p_0i)
    T_iN = np.zeros((*R_iN.shape[:2], 4, 4))
    T_iN[..., :3, :3] = R_iN
    T_iN[..., :3, 3] = p_iN
    T_iN[..., 3, 3] = 1.0
    # ∂T_0N = T_0_(i−1) · ∂T_i · T_i→N
    dT_0N = np.einsum("bnij,bnkjl,bnlm->bnkim", frames[:, :-1], dT, T_iN)
    B, N = flat.shape[:2]
    J = np.empty((B, 6, 2 * N))
    lin = dT_0N[..., :3, 3]  # (B, N, 2, 3)
    # ω^ = ∂R · Rᵀ
    W = np.einsum("bnkij,blj->bnkil", dT_0N[..., :3, :3], T_0N[:, :3, :3])
    ang = np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)
    J[:, :3, :] = lin.reshape(B, 2 * N, 3).transpose(0, 2, 1)
    J[:, 3:, :] = ang.reshape(B, 2 * N, 3).transpose(0, 2, 1)
    return J.reshape((*lead, 6, 2 * N))


def jacobian(robot: Robot, q: ArrayLike) -> FloatArray:
    """Geometric tip Jacobian with respect to (α_1, β_1, …, α_N, β_N); (..., 6, 2N).

    Singular at β_i = 0 (α_i undefined there): use :func:`jacobian_uv` near it.
    """
    q = np.asarray(q, dtype=float)
    uv = uv_from_q(q)
    J_uv = jacobian_uv(robot, uv)
    a, b = q[..., 0], q[..., 1]
    # ∂(u, v)/∂(α, β) per unit: [[−β sin α, cos α], [β cos α, sin α]]
    C = np.stack(
        [np.stack([-b * np.sin(a), np.cos(a)], -1), np.stack([b * np.cos(a), np.sin(a)], -1)],
        axis=-2,
    )  # (..., N, 2(uv), 2(ab))
    Ju = J_uv.reshape((*J_uv.shape[:-1], robot.n_units, 2))
    out = np.einsum("...rnk,...nkj->...rnj", Ju, C)
    return out.reshape(J_uv.shape)
