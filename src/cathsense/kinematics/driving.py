"""Driving space (PHYSICS.md §2, article eqs. 3–4): joints ↔ cable pulls ↔ motor angles.

A cable of unit i at (r_i, φ_ij) passes through units 1…i and is shortened by

    s_ij = Σ_{k≤i} r_i·β_k·cos(α_k − φ_ij) = r_i·(cos φ_ij, sin φ_ij)·Σ_{k≤i} (u_k, v_k),

which is linear in (u, v); the exact inverse goes unit by unit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cathsense.kinematics.forward import q_from_uv, uv_from_q
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


def _hole_dirs(robot: Robot) -> FloatArray:
    """(cos φ_ij, sin φ_ij), shape (N, 3, 2)."""
    phi = robot.hole_angles
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def pulls_from_uv(robot: Robot, uv: ArrayLike) -> FloatArray:
    """Cable pulls s_ij (m); uv (..., N, 2) → (..., N, 3)."""
    uv = np.asarray(uv, dtype=float)
    W = np.cumsum(uv, axis=-2)  # Σ_{k≤i} (u_k, v_k)
    return robot.hole_radii[:, None] * np.einsum("njc,...nc->...nj", _hole_dirs(robot), W)


def cable_pulls(robot: Robot, q: ArrayLike) -> FloatArray:
    """Cable pulls s_ij (m) from joint variables; q (..., N, 2) → (..., N, 3)."""
    return pulls_from_uv(robot, uv_from_q(q))


def uv_from_pulls(robot: Robot, pulls: ArrayLike) -> FloatArray:
    """Exact inverse of :func:`pulls_from_uv`; pulls (..., N, 3) → (..., N, 2).

    Uses (2 / (3 r_i))·Σ_j s_ij (cos φ_ij, sin φ_ij) = Σ_{k≤i}(u_k, v_k), which holds
    for three holes 120° apart; the common mode Σ_j s_ij is ignored (see
    :func:`common_mode`).
    """
    s = np.asarray(pulls, dtype=float)
    if s.shape[-2:] != (robot.n_units, 3):
        raise ValueError(f"cable pulls must have shape (..., {robot.n_units}, 3), got {s.shape}")
    W = (2.0 / (3.0 * robot.hole_radii))[:, None] * np.einsum(
        "njc,...nj->...nc", _hole_dirs(robot), s
    )
    uv = W.copy()
    uv[..., 1:, :] -= W[..., :-1, :]
    return uv


def joints_from_pulls(robot: Robot, pulls: ArrayLike) -> FloatArray:
    """Joint variables (α, β) from cable pulls; (..., N, 3) → (..., N, 2)."""
    return q_from_uv(uv_from_pulls(robot, pulls))


def common_mode(pulls: ArrayLike) -> FloatArray:
    """Σ_j s_ij per unit, (..., N, 3) → (..., N): zero for an inextensible backbone."""
    return np.asarray(pulls, dtype=float).sum(axis=-1)


def cable_free_lengths(robot: Robot) -> FloatArray:
    """Length of each unit's cables from drum to end disk, straight robot, shape (N,)."""
    return robot.cables.routed_length + np.cumsum(robot.lengths)


def cable_stretch(robot: Robot, tensions: ArrayLike) -> FloatArray:
    """Elastic elongation T·ℓ/(E·A) of every cable (m); tensions (..., N, 3) → (..., N, 3)."""
    T = np.asarray(tensions, dtype=float)
    return T * cable_free_lengths(robot)[:, None] / robot.cables.axial_stiffness


def backbone_compression(robot: Robot, tensions: ArrayLike) -> FloatArray:
    """Axial shortening of every cable's path by the compressed backbone (m), (..., N, 3).

    Unit k carries the pull of every cable crossing it (units ≥ k), so it shortens by
    δ_k = L_k·Σ_{i≥k} Σ_j T_ij / (E_k·A_k); a cable of unit i loses Σ_{k≤i} δ_k of
    path. This is common mode (the same for the three cables of a unit) and so does
    not change the joint variables, but a position-controlled motor must take it up.
    """
    T = np.asarray(tensions, dtype=float)
    carried = np.flip(np.cumsum(np.flip(T.sum(axis=-1), axis=-1), axis=-1), axis=-1)
    EA = np.array([u.youngs_modulus * u.area for u in robot.units])
    delta = robot.lengths * carried / EA  # (..., N)
    return np.repeat(np.cumsum(delta, axis=-1)[..., None], 3, axis=-1)


def motor_angles_from_pulls(
    robot: Robot, pulls: ArrayLike, tensions: ArrayLike | None = None, compression: bool = False
) -> FloatArray:
    """Motor angles θ_ij = G·w_ij/ρ (rad) of the wound length w; (..., N, 3) → (..., N, 3).

    With ``tensions`` the motor also takes up each cable's elastic stretch, and with
    ``compression`` the backbone's axial compression under them. The stretch is that of
    the cable still unwound, ℓ_free − w (a motor that reels in shortens the free span):
    s = w − (ℓ_free − w)·T/(E·A), exact for a Hookean cable of uniform tension.
    """
    s = np.asarray(pulls, dtype=float)
    if tensions is None:
        return s / robot.actuation.pull_per_rad
    if compression:
        s = s + backbone_compression(robot, tensions)
    e = np.asarray(tensions, dtype=float) / robot.cables.axial_stiffness
    wound = (s + cable_free_lengths(robot)[:, None] * e) / (1.0 + e)
    return wound / robot.actuation.pull_per_rad


def pulls_from_motor_angles(
    robot: Robot, motor_rad: ArrayLike, tensions: ArrayLike | None = None, compression: bool = False
) -> FloatArray:
    """Inverse of :func:`motor_angles_from_pulls`; (..., N, 3) → (..., N, 3)."""
    wound = np.asarray(motor_rad, dtype=float) * robot.actuation.pull_per_rad
    if tensions is None:
        return wound
    e = np.asarray(tensions, dtype=float) / robot.cables.axial_stiffness
    s = wound - (cable_free_lengths(robot)[:, None] - wound) * e
    if compression:
        s = s - backbone_compression(robot, tensions)
    return s


def motor_angles(robot: Robot, q: ArrayLike, tensions: ArrayLike | None = None) -> FloatArray:
    """Motor angles (rad) that hold joint variables q (..., N, 2) → (..., N, 3)."""
    return motor_angles_from_pulls(robot, cable_pulls(robot, q), tensions)


def joints_from_motor_angles(
    robot: Robot, motor_rad: ArrayLike, tensions: ArrayLike | None = None
) -> FloatArray:
    """Joint variables (..., N, 2) from motor angles (..., N, 3)."""
    return joints_from_pulls(robot, pulls_from_motor_angles(robot, motor_rad, tensions))
