"""Inverse kinematics by damped least squares in (u, v), within joint limits.

Working in (u, v) keeps the problem smooth at β = 0, where α is undefined. The
joint limit β_i ≤ β_max,i is a disk |(u_i, v_i)| ≤ β_max,i; steps are projected
onto it. Levenberg–Marquardt damping adapts per sample, and samples that stall
are restarted from a fixed set of seeds (deterministic results).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cathsense.kinematics.forward import forward_uv, q_from_uv, uv_from_q
from cathsense.kinematics.jacobian import jacobian_uv
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class IKResult:
    """q: (..., N, 2); reached, residual_m, iterations: (...,).

    residual_m is the norm of the position error (m), plus, when a direction
    was requested, the tip-axis error (rad) weighted by ``direction_weight_m``.
    """

    q: FloatArray
    reached: NDArray[np.bool_]
    residual_m: FloatArray
    iterations: NDArray[np.int64]


def _project(uv: FloatArray, beta_max: FloatArray) -> FloatArray:
    beta = np.hypot(uv[..., 0], uv[..., 1])
    scale = np.minimum(1.0, beta_max / np.maximum(beta, 1e-300))
    return uv * scale[..., None]


def _error(
    robot: Robot, uv: FloatArray, target: FloatArray, direction: FloatArray | None, w: float
) -> tuple[FloatArray, FloatArray]:
    """Task error (B, m) and the frames' tip transforms (B, 4, 4)."""
    T = forward_uv(robot, uv)[:, -1]
    e = target - T[:, :3, 3]
    if direction is not None:
        e = np.concatenate([e, w * (direction - T[:, :3, 2])], axis=-1)
    return e, T


def _task_jacobian(
    robot: Robot, uv: FloatArray, T: FloatArray, direction: bool, w: float
) -> FloatArray:
    J = jacobian_uv(robot, uv)  # (B, 6, 2N)
    if not direction:
        return J[:, :3]
    z = T[:, :3, 2]
    # ż = ω × z = −[z]× ω
    zx = np.zeros((z.shape[0], 3, 3))
    zx[:, 0, 1], zx[:, 0, 2], zx[:, 1, 2] = -z[:, 2], z[:, 1], -z[:, 0]
    zx -= zx.transpose(0, 2, 1)
    Jz = -np.einsum("bij,bjk->bik", zx, J[:, 3:])
    return np.concatenate([J[:, :3], w * Jz], axis=1)


def _solve_lm(
    robot: Robot,
    uv: FloatArray,
    target: FloatArray,
    direction: FloatArray | None,
    w: float,
    tol: float,
    max_iter: int,
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    beta_max = robot.beta_max
    lam = np.full(uv.shape[0], 1e-3)
    e, T = _error(robot, uv, target, direction, w)
    err = np.linalg.norm(e, axis=-1)
    iters = np.zeros(uv.shape[0], dtype=np.int64)
    L = robot.total_length
    for _ in range(max_iter):
        active = err > tol * 1e-2
        if not active.any():
            break
        iters += active
        J = _task_jacobian(robot, uv, T, direction is not None, w)
        m = J.shape[1]
        JJt = np.einsum("bij,bkj->bik", J, J)
        # The task Jacobian is rank-deficient by construction when a direction is asked
        # (ż ⊥ z: 3 rows, 2 DOF) or when there are fewer joints than rows; a damping floor
        # relative to J's scale keeps A invertible once λ has shrunk (else LinAlgError).
        mu = (lam * L) ** 2 + 1e-12 * np.trace(JJt, axis1=1, axis2=2) / m
        A = JJt + mu[:, None, None] * np.eye(m)
        step = np.einsum("bji,bj->bi", J, np.linalg.solve(A, e[..., None])[..., 0])
        cand = _project(uv + step.reshape(uv.shape), beta_max)
        e_new, T_new = _error(robot, cand, target, direction, w)
        err_new = np.linalg.norm(e_new, axis=-1)
        at_limit = np.hypot(uv[..., 0], uv[..., 1]) >= beta_max * (1.0 - 1e-9)  # (B, N)
        if at_limit.any():
            # active set: a unit on its limit may only move along it; try that step too
            # and keep the better of the two (the free step may also leave the limit)
            r_hat = uv / np.maximum(np.hypot(uv[..., 0], uv[..., 1]), 1e-300)[..., None]
            P = np.eye(2) - np.where(at_limit[..., None, None], 1.0, 0.0) * np.einsum(
                "bni,bnj->bnij", r_hat, r_hat
            )
            B_, N_ = uv.shape[:2]
            Pb = np.zeros((B_, 2 * N_, 2 * N_))
            for i in range(N_):
                Pb[:, 2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = P[:, i]
            Jt = np.einsum("bij,bjk->bik", J, Pb)
            JJt_t = np.einsum("bij,bkj->bik", Jt, Jt)
            A_t = JJt_t + mu[:, None, None] * np.eye(m)
            step_t = np.einsum("bji,bj->bi", Jt, np.linalg.solve(A_t, e[..., None])[..., 0])
            cand_t = _project(uv + step_t.reshape(uv.shape), beta_max)
            e_t, T_t = _error(robot, cand_t, target, direction, w)
            err_t = np.linalg.norm(e_t, axis=-1)
            use_t = err_t < err_new
            cand = np.where(use_t[:, None, None], cand_t, cand)
            e_new = np.where(use_t[:, None], e_t, e_new)
            T_new = np.where(use_t[:, None, None], T_t, T_new)
            err_new = np.where(use_t, err_t, err_new)
        better = (err_new < err) & active
        uv = np.where(better[:, None, None], cand, uv)
        e = np.where(better[:, None], e_new, e)
        T = np.where(better[:, None, None], T_new, T)
        err = np.where(better, err_new, err)
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.minimum(lam * 4.0, 1e6))
    return uv, err, iters


def inverse(
    robot: Robot,
    target_m: ArrayLike,
    direction: ArrayLike | None = None,
    q0: ArrayLike | None = None,
    *,
    tol_m: float = 1e-7,
    max_iter: int = 200,
    restarts: int = 8,
    direction_weight_m: float | None = None,
) -> IKResult:
    """Joint variables that put the tip at ``target_m`` (..., 3), optionally along ``direction``.

    direction: (..., 3) desired tip z-axis (normalised here). q0: (..., N, 2) start.
    Returns an :class:`IKResult` whose ``reached`` says whether the residual is
    within ``tol_m``; unreachable targets return the closest configuration found.
    """
    tgt = np.asarray(target_m, dtype=float)
    if tgt.shape[-1] != 3 or not np.all(np.isfinite(tgt)):
        raise ValueError(f"target_m must be finite with shape (..., 3), got {tgt.shape}")
    lead = tgt.shape[:-1]
    tgt = tgt.reshape(-1, 3)
    B, N = tgt.shape[0], robot.n_units
    d = None
    if direction is not None:
        d = np.broadcast_to(np.asarray(direction, dtype=float), (*lead, 3)).reshape(-1, 3)
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        if not np.all(np.isfinite(d)) or np.any(norm < 1e-12):
            raise ValueError("direction must be a finite non-zero vector")
        d = d / norm
    w = robot.total_length if direction_weight_m is None else direction_weight_m
    if q0 is None:
        uv = np.zeros((B, N, 2))
        uv[..., 0] = 1e-3  # off the straight pose, where a target on the axis is ambiguous
    else:
        uv = np.broadcast_to(uv_from_q(q0), (*lead, N, 2)).reshape(B, N, 2).copy()
    uv = _project(uv, robot.beta_max)
    uv, err, iters = _solve_lm(robot, uv, tgt, d, w, tol_m, max_iter)
    rng = np.random.default_rng(12345)
    for _ in range(restarts):
        todo = err > tol_m
        if not todo.any():
            break
        seeds = rng.uniform(-1, 1, size=(int(todo.sum()), N, 2)) * robot.beta_max[:, None] * 0.7
        uv_r, err_r, it_r = _solve_lm(
            robot,
            _project(seeds, robot.beta_max),
            tgt[todo],
            None if d is None else d[todo],
            w,
            tol_m,
            max_iter,
        )
        idx = np.flatnonzero(todo)
        better = err_r < err[idx]
        uv[idx[better]] = uv_r[better]
        err[idx[better]] = err_r[better]
        iters[idx] += it_r
    q = q_from_uv(uv)
    return IKResult(
        q=q.reshape((*lead, N, 2)),
        reached=(err <= tol_m).reshape(lead),
        residual_m=err.reshape(lead),
        iterations=iters.reshape(lead),
    )
