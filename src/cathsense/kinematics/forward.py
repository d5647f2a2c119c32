"""Forward kinematics (PHYSICS.md §2, article eqs. 1–2), vectorised over a leading batch axis.

Joint variables q have shape (..., N, 2) holding (α_i, β_i). Internally the
singularity-free pair (u_i, v_i) = (β_i cos α_i, β_i sin α_i) is used.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cathsense._kernels import kinematics as _kernels
from cathsense.robot import Robot
from cathsense.util.types import FloatArray

_EYE4 = np.eye(4)


def uv_from_q(q: ArrayLike) -> FloatArray:
    """(α, β) → (u, v) = (β cos α, β sin α); shape (..., 2) → (..., 2)."""
    q = np.asarray(q, dtype=float)
    # into one array (np.stack costs more than the maths on a robot's few units)
    out = np.empty((*q.shape[:-1], 2))
    beta = q[..., 1]
    np.multiply(beta, np.cos(q[..., 0]), out=out[..., 0])
    np.multiply(beta, np.sin(q[..., 0]), out=out[..., 1])
    return out


def q_from_uv(uv: ArrayLike) -> FloatArray:
    """(u, v) → (α, β) with β ≥ 0 and α ∈ (−π, π]; α = 0 where β = 0. Shape (..., 2)."""
    uv = np.asarray(uv, dtype=float)
    out = np.empty((*uv.shape[:-1], 2))
    beta = np.hypot(uv[..., 0], uv[..., 1], out=out[..., 1])
    out[..., 0] = np.where(beta > 0.0, np.arctan2(uv[..., 1], uv[..., 0]), 0.0)
    return out


def _batch_uv(uv: FloatArray, n_units: int) -> tuple[FloatArray, tuple[int, ...]]:
    if uv.ndim < 2 or uv.shape[-2:] != (n_units, 2):
        raise ValueError(f"joint variables must have shape (..., {n_units}, 2), got {uv.shape}")
    lead = uv.shape[:-2]
    return np.ascontiguousarray(uv.reshape(-1, n_units, 2)), lead


def forward_uv(robot: Robot, uv: ArrayLike, T_0: FloatArray | None = None) -> FloatArray:
    """Frames T_0_i, i = 0…N, from (u, v); uv (..., N, 2) → (..., N + 1, 4, 4)."""
    flat, lead = _batch_uv(np.asarray(uv, dtype=float), robot.n_units)
    base = _EYE4 if T_0 is None else np.ascontiguousarray(T_0, dtype=float)
    out = _kernels.forward_uv(flat, robot.lengths, base)
    return out.reshape((*lead, robot.n_units + 1, 4, 4))


def forward(robot: Robot, q: ArrayLike, T_0: FloatArray | None = None) -> FloatArray:
    """Frames T_0_i of every disk frame {i}, i = 0…N (i = 0 is the base).

    q: (..., N, 2) joint variables (α_i, β_i) in rad. Returns (..., N + 1, 4, 4).
    """
    flat, lead = _batch_uv(np.asarray(q, dtype=float), robot.n_units)
    base = _EYE4 if T_0 is None else np.ascontiguousarray(T_0, dtype=float)
    out = _kernels.forward_q(flat, robot.lengths, base)
    return out.reshape((*lead, robot.n_units + 1, 4, 4))


def tip_pose(robot: Robot, q: ArrayLike) -> FloatArray:
    """T_0_N, shape (..., 4, 4)."""
    return forward(robot, q)[..., -1, :, :]


def unit_transform(q_i: ArrayLike, length: float) -> FloatArray:
    """T_prev_i of one unit from q_i (..., 2) and its length; returns (..., 4, 4)."""
    uv = uv_from_q(q_i)
    flat = np.ascontiguousarray(uv.reshape(-1, 1, 2))
    out = _kernels.forward_uv(flat, np.array([float(length)]), _EYE4)[:, 1]
    return out.reshape((*uv.shape[:-1], 4, 4))


def arc_points(
    robot: Robot, q: ArrayLike, unit: int, sigma: ArrayLike, frames: FloatArray | None = None
) -> FloatArray:
    """Poses at arc fractions ``sigma`` (M,) of ``unit`` (0-based) for a single q (N, 2).

    A sub-arc of fraction σ of a constant-curvature unit is the same arc with
    β scaled by σ. Returns (M, 4, 4) in frame {0}.
    """
    q = np.asarray(q, dtype=float)
    sig = np.ascontiguousarray(np.atleast_1d(np.asarray(sigma, dtype=float)))
    T_0_prev = np.ascontiguousarray((forward(robot, q) if frames is None else frames)[unit])
    return _kernels.arc_poses(
        T_0_prev, float(q[unit, 0]), float(q[unit, 1]), float(robot.lengths[unit]), sig
    )


def backbone_points(robot: Robot, q: ArrayLike, samples_per_unit: int = 20) -> FloatArray:
    """Backbone positions sampled along every unit, base included.

    q: (..., N, 2). Returns (..., N·samples_per_unit + 1, 3) in frame {0}.
    """
    q = np.asarray(q, dtype=float)
    lead = q.shape[:-2]
    flat = q.reshape(-1, robot.n_units, 2)
    sig = np.arange(1, samples_per_unit + 1) / samples_per_unit
    out = np.empty((flat.shape[0], robot.n_units * samples_per_unit + 1, 3))
    for b, qb in enumerate(flat):
        frames = forward(robot, qb)
        out[b, 0] = frames[0, :3, 3]
        for i in range(robot.n_units):
            pts = arc_points(robot, qb, i, sig, frames)[:, :3, 3]
            out[b, 1 + i * samples_per_unit : 1 + (i + 1) * samples_per_unit] = pts
    return out.reshape((*lead, -1, 3))


def joints_from_rotation(R_prev_i: ArrayLike) -> FloatArray:
    """Joint variables (α, β) of a unit from its end-disk rotation relative to its base.

    Uses only the end-disk z-axis z = (sin β cos α, sin β sin α, cos β), so a
    twisted rod (Cosserat) gets the joint variables of §2 as the cables see them.
    R_prev_i: (..., 3, 3). Returns (..., 2).
    """
    R = np.asarray(R_prev_i, dtype=float)
    z = R[..., :3, 2]
    s = np.hypot(z[..., 0], z[..., 1])
    beta = np.arctan2(s, z[..., 2])
    alpha = np.where(s > 0.0, np.arctan2(z[..., 1], z[..., 0]), 0.0)
    return np.stack([alpha, beta], axis=-1)
