"""Cable forces on the units (PHYSICS.md §3, article eqs. 5–11).

The distributed channel pressure T·κ_c plus the end-disk pull of a frictionless
cable sum to one force T at the cable's base guide hole along −z_(i−1); so the
cables act on unit i like

    F_d,i = (0, 0, −Σ_j T_ij),   N_d,i = r_i Σ_j T_ij (−sin φ_ij, cos φ_ij, 0)

about o_(i−1) in frame {i−1}. tests/statics/test_equivalence.py integrates the
distributed load to prove it.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from cathsense.robot import Robot
from cathsense.util.types import FloatArray


def _moment_dirs(robot: Robot) -> FloatArray:
    """(−sin φ_ij, cos φ_ij), shape (N, 3, 2)."""
    phi = robot.hole_angles
    return np.stack([-np.sin(phi), np.cos(phi)], axis=-1)


def driving_moments(robot: Robot, tensions: ArrayLike) -> FloatArray:
    """M_i = r_i Σ_j T_ij (−sin φ_ij, cos φ_ij); tensions (..., N, 3) → (..., N, 2) in N·m."""
    T = np.asarray(tensions, dtype=float)
    return robot.hole_radii[:, None] * np.einsum("njc,...nj->...nc", _moment_dirs(robot), T)


def driving_wrench(robot: Robot, tensions: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Equivalent force and moment of each unit's own cables at o_(i−1) in frame {i−1}.

    tensions: (..., N, 3). Returns (F_d, N_d), each (..., N, 3).
    """
    T = np.asarray(tensions, dtype=float)
    M = driving_moments(robot, T)
    F = np.zeros((*T.shape[:-1], 3))
    F[..., 2] = -T.sum(axis=-1)
    N = np.zeros_like(F)
    N[..., :2] = M
    return F, N


def tensions_from_moments(
    robot: Robot, moments: ArrayLike, min_tension: float | None = None
) -> FloatArray:
    """Cable tensions that produce driving moments M (..., N, 2) → (..., N, 3).

    T_ij = T_pre + (2 / (3 r_i))·(−M_x sin φ_ij + M_y cos φ_ij); the pretension
    policy sets T_pre per unit so the slackest cable carries ``min_tension``
    (default: the robot's cables.min_tension).
    """
    M = np.asarray(moments, dtype=float)
    t_min = robot.cables.min_tension if min_tension is None else min_tension
    diff = (2.0 / (3.0 * robot.hole_radii))[:, None] * np.einsum(
        "njc,...nc->...nj", _moment_dirs(robot), M
    )
    return diff - diff.min(axis=-1, keepdims=True) + t_min


class CableFriction(Protocol):
    """Hook for cable friction: motor-side tension → end-disk tension.

    tension_motor_N, wrap_rad, pull_rate: (..., N, 3). The later friction issue
    provides a capstan model; the default is frictionless.
    """

    def end_tension(
        self, tension_motor_N: FloatArray, wrap_rad: FloatArray, pull_rate: FloatArray
    ) -> FloatArray: ...


class NoFriction:
    """Frictionless cables: the end-disk tension equals the motor-side tension."""

    def end_tension(
        self, tension_motor_N: FloatArray, wrap_rad: FloatArray, pull_rate: FloatArray
    ) -> FloatArray:
        return tension_motor_N


def tensions_from_motor_torques(robot: Robot, torque_Nm: ArrayLike) -> FloatArray:
    """Motor-side cable tension T = η·G·τ/ρ, any shape (…, N, 3)."""
    return np.asarray(robot.actuation.tension_from_torque(np.asarray(torque_Nm, dtype=float)))


def motor_torques_from_tensions(robot: Robot, tension_N: ArrayLike) -> FloatArray:
    """Motor output torque τ = T·ρ/(η·G), any shape (…, N, 3)."""
    return np.asarray(robot.actuation.torque_from_tension(np.asarray(tension_N, dtype=float)))
