"""Robot description → kernel parameters, and the constant-curvature initial guesses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.robot import Robot

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimOptions:
    """Numerical and modelling options.

    steps_per_unit: RK4 steps per unit (global error ∝ steps⁻⁴; 24 keeps the shape within
    ~1e-8 of L at β = 90°, tests raise it for closed-form checks).
    shear_extension_scale: multiplies G·A and E·A (large → Kirchhoff rod, inextensible).
    gravity: apply the robot description's gravity (distributed dead load).
    tol: convergence threshold on the scaled residual (∞-norm).
    max_iter: Newton iterations before giving up.
    """

    steps_per_unit: int = 24
    shear_extension_scale: float = 1.0
    gravity: bool = False
    tol: float = 1e-11
    max_iter: int = 40

    def __post_init__(self) -> None:
        if self.steps_per_unit < 1:
            raise ValueError(f"steps_per_unit: must be >= 1 (got {self.steps_per_unit})")
        if not self.shear_extension_scale > 0:
            raise ValueError("shear_extension_scale: must be > 0")
        if not self.tol > 0:
            raise ValueError("tol: must be > 0")


@dataclass(frozen=True)
class KernelParams:
    """Packed arrays for :mod:`cathsense.sim.shoot` (see its docstring)."""

    up: FloatArray  # (N, 10)
    phi: FloatArray  # (N, 3)
    rm: FloatArray  # (N, 3, 3)
    sc: FloatArray  # (6,)
    fd: FloatArray  # (3,)
    free_length: FloatArray  # (N, 3) cable length drum→termination, straight and unloaded


def kernel_params(robot: Robot, opt: SimOptions) -> KernelParams:
    N = robot.n_units
    up = np.zeros((N, 10))
    rm = np.zeros((N, 3, 3))
    for i, u in enumerate(robot.units):
        nu = u.poisson_ratio
        kappa = 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)  # Timoshenko shear coefficient, solid circle
        if u.backbone_inner_diameter > 0:
            kappa = 0.5  # thin-walled tube
        ga = kappa * u.shear_modulus * u.area * opt.shear_extension_scale
        ea = u.youngs_modulus * u.area * opt.shear_extension_scale
        up[i, 0:3] = (u.bending_stiffness, u.bending_stiffness, u.torsional_stiffness)
        up[i, 3:6] = (ga, ga, ea)
        up[i, 6] = u.hole_radius
        up[i, 7] = math.nan
        up[i, 8] = u.length
        rm[i, :, 0] = u.hole_radius * np.cos(u.hole_angles)
        rm[i, :, 1] = u.hole_radius * np.sin(u.hole_angles)
    Lt = robot.total_length
    fs = float(robot.bending_stiffness.min()) / Lt**2
    cab = robot.cables
    sc = np.array([fs, Lt, cab.min_tension, cab.axial_stiffness, cab.routed_length, 0.0])
    fd = np.zeros(3)
    if opt.gravity and robot.gravity is not None:
        fd = robot.gravity.linear_density_kg_m * np.asarray(robot.gravity.vector_m_s2, float)
    cum = np.cumsum(robot.lengths)
    free = np.repeat((cab.routed_length + cum)[:, None], 3, axis=1)
    return KernelParams(up, robot.hole_angles, rm, sc, fd, free)


# --- constant-curvature helpers (initial guesses only; the kinematics module is the reference)


def cc_transform(alpha: float, beta: float, L: float) -> FloatArray:
    """T_(i−1)_i (4, 4) of PHYSICS.md §2 eq. 1, smooth at β = 0."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    Rz = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rz.T
    if abs(beta) < 1e-6:
        f1 = L * (beta / 2.0 - beta**3 / 24.0)
        f2 = L * (1.0 - beta**2 / 6.0)
    else:
        f1 = L * (1.0 - cb) / beta
        f2 = L * sb / beta
    T[:3, 3] = (f1 * ca, f1 * sa, f2)
    return T


def cc_point(q: FloatArray, lengths: FloatArray, unit: int, sigma: float) -> FloatArray:
    """Pose (4, 4) in {0} of the point at arc fraction sigma of ``unit`` on the CC shape q."""
    T = np.eye(4)
    for i in range(unit):
        T = T @ cc_transform(q[i, 0], q[i, 1], lengths[i])
    return T @ cc_transform(q[unit, 0], sigma * q[unit, 1], sigma * lengths[unit])


def cc_free_moments(robot: Robot, q: FloatArray) -> FloatArray:
    """Driving moments M_i (N, 2) holding q in free space (PHYSICS.md §4, exact for CC)."""
    K = robot.bending_stiffness
    L = robot.lengths
    kappa = (K * q[:, 1] / L)[:, None] * np.stack([-np.sin(q[:, 0]), np.cos(q[:, 0])], axis=1)
    M = kappa.copy()
    M[:-1] -= kappa[1:]
    return M


def cc_q_from_moments(robot: Robot, M: FloatArray) -> FloatArray:
    """Free-space joint variables (N, 2) produced by driving moments M (N, 2)."""
    S = np.cumsum(M[::-1], axis=0)[::-1]
    u = S * (robot.lengths / robot.bending_stiffness)[:, None]
    beta = np.hypot(u[:, 0], u[:, 1])
    alpha = np.arctan2(-u[:, 0], u[:, 1])
    return np.stack([alpha, beta], axis=1)


def moments_from_tensions(robot: Robot, T: FloatArray) -> FloatArray:
    """M_i = r_i Σ_j T_ij (−sin φ_ij, cos φ_ij), shape (N, 2)."""
    phi = robot.hole_angles
    r = robot.hole_radii[:, None]
    return np.stack([(-r * T * np.sin(phi)).sum(1), (r * T * np.cos(phi)).sum(1)], axis=1)


def pulls_to_q(robot: Robot, pulls: FloatArray) -> FloatArray:
    """PHYSICS.md §2 inverse: cable pulls s_ij (N, 3) → joint variables (N, 2), unit by unit."""
    N = robot.n_units
    phi = robot.hole_angles
    r = robot.hole_radii
    q = np.zeros((N, 2))
    for i in range(N):
        sp = pulls[i] - sum(r[i] * q[k, 1] * np.cos(q[k, 0] - phi[i]) for k in range(i))
        uv = 2.0 / (3.0 * r[i]) * np.array([sp @ np.cos(phi[i]), sp @ np.sin(phi[i])])
        q[i] = (math.atan2(uv[1], uv[0]), math.hypot(uv[0], uv[1]))
    return q


def cc_pulls(robot: Robot, q: FloatArray) -> FloatArray:
    """Geometric pulls s_ij (N, 3) of PHYSICS.md §2 for joint variables q."""
    phi = robot.hole_angles
    r = robot.hole_radii
    out = np.zeros((robot.n_units, 3))
    for i in range(robot.n_units):
        for k in range(i + 1):
            out[i] += r[i] * q[k, 1] * np.cos(q[k, 0] - phi[i])
    return out
