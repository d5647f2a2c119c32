"""ΔM's noise covariance per unit, its information matrix and whitening (2 × 2 per unit).

M_k = r_k Σ_j T_kj v_kj with v_kj = (−sin φ_kj, cos φ_kj) (PHYSICS.md §4), so independent
per-cable tension errors of std σ_kj give ΔM_k the covariance

    C_k = r_k² Σ_j σ_kj² v_kj v_kjᵀ          (2, 2),

isotropic, r_k² σ² (3/2) I, only for equal σ_kj at 120° (:func:`cathsense.estimation.
dM_noise_std`). A cable with a larger error, a cable stuck in its holes for one, widens
C_k along its own direction v_kj only. The χ² test uses the information C_k⁻¹
(χ²_k = ΔM_kᵀ C_k⁻¹ ΔM_k, 2 dof) and the solves the symmetric whitening C_k^(−1/2), so that
‖C_k^(−1/2) ΔM_k‖² is the same χ²; for an isotropic C_k both reduce to the scalar weights
1/s_k² and 1/s_k.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cathsense.robot import Robot
from cathsense.util.types import FloatArray

STD_FLOOR_N = 1e-6  # each cable's std is floored here (as in dM_noise_var)


def cable_directions(robot: Robot) -> FloatArray:
    """v_kj = (−sin φ_kj, cos φ_kj): unit k's moment per N of cable j per m of radius, (N, 3, 2)."""
    phi = robot.hole_angles
    return np.asarray(np.stack([-np.sin(phi), np.cos(phi)], axis=-1), dtype=np.float64)


def dM_cov(robot: Robot, tension_std_N: FloatArray, floor_N: float = STD_FLOOR_N) -> FloatArray:
    """Covariance (N, 2, 2) N²·m² of ΔM_k for independent per-cable tension std (N, 3) N.

    Each σ is floored at ``floor_N`` (0: no floor, for an extra term added to a noise that
    already has one).
    """
    s = np.asarray(tension_std_N, dtype=float)
    if s.shape != (robot.n_units, 3):
        raise ValueError(f"tension_std_N: expected shape ({robot.n_units}, 3), got {s.shape}")
    if floor_N > 0:
        s = np.maximum(s, floor_N)
    v = cable_directions(robot)
    cov = np.einsum("kj,kja,kjb->kab", s * s, v, v)
    return np.asarray(robot.hole_radii[:, None, None] ** 2 * cov, dtype=np.float64)


def isotropic_cov(var: FloatArray) -> FloatArray:
    """var (N,) per-component variances as covariances (N, 2, 2)."""
    return np.asarray(np.asarray(var, dtype=float)[:, None, None] * np.eye(2), dtype=np.float64)


class DMWeights(NamedTuple):
    """The weights of one sample's ΔM: information C⁻¹ (N, 2, 2), whitening C^(−1/2)
    (N, 2, 2), a conservative isotropic whitening 1/√λ_max(C) (N,) for solvers that take
    one weight per unit, and the covariance C (N, 2, 2) itself."""

    info: FloatArray
    whiten: FloatArray
    iso: FloatArray
    cov: FloatArray


def weights(cov: FloatArray) -> DMWeights:
    """:class:`DMWeights` of covariances (N, 2, 2), which must be positive definite.

    Raises ValueError naming the unit where one is not.
    """
    C = np.asarray(cov, dtype=float)
    a, c = C[:, 0, 0], C[:, 1, 1]
    b = 0.5 * (C[:, 0, 1] + C[:, 1, 0])
    det = a * c - b * b
    ok = np.isfinite(det) & (det > 0) & (a > 0)
    if not np.all(ok):
        raise ValueError(f"dM covariance of unit {int(np.argmin(ok)) + 1} is not positive definite")
    # closed forms of a 2 × 2 SPD matrix: inverse; square root √M = (M + √det·I)/√(tr + 2√det)
    ia, ib, ic = c / det, -b / det, a / det
    s = np.sqrt(ia * ic - ib * ib)
    t = np.sqrt(ia + ic + 2.0 * s)
    n = a.shape[0]
    info = np.empty((n, 2, 2))
    info[:, 0, 0], info[:, 0, 1], info[:, 1, 0], info[:, 1, 1] = ia, ib, ib, ic
    whiten = np.empty((n, 2, 2))
    whiten[:, 0, 0], whiten[:, 1, 1] = (ia + s) / t, (ic + s) / t
    whiten[:, 0, 1] = whiten[:, 1, 0] = ib / t
    lam_max = 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)
    iso = 1.0 / np.sqrt(lam_max)
    C = np.empty((n, 2, 2))
    C[:, 0, 0], C[:, 0, 1], C[:, 1, 0], C[:, 1, 1] = a, b, b, c
    return DMWeights(
        np.ascontiguousarray(info),
        np.ascontiguousarray(whiten),
        np.asarray(iso, np.float64),
        np.ascontiguousarray(C),
    )


def isotropic_weights(var: FloatArray) -> DMWeights:
    """:class:`DMWeights` of isotropic variances (N,): exactly 1/var and 1/√var."""
    v = np.asarray(var, dtype=float)
    if not np.all(np.isfinite(v) & (v > 0)):
        raise ValueError("dM variances must be finite and > 0")
    eye = np.eye(2)
    return DMWeights(
        np.ascontiguousarray((1.0 / v)[:, None, None] * eye),
        np.ascontiguousarray((1.0 / np.sqrt(v))[:, None, None] * eye),
        np.asarray(1.0 / np.sqrt(v), dtype=np.float64),
        isotropic_cov(v),
    )


def sample_weights(
    robot: Robot,
    base: DMWeights,
    tension_std_N: FloatArray | None = None,
    extra_cov: FloatArray | None = None,
) -> DMWeights:
    """One sample's ΔM weights: ``base`` (the configured noise), or the per-sample
    per-cable std (N, 3) N's covariance (:func:`dM_cov`) in its place, plus an extra
    covariance (N, 2, 2) (a stuck cable's interval, :class:`cathsense.estimation.friction.
    Compensated`). ``base`` itself when neither is given."""
    if extra_cov is not None and not np.any(extra_cov):
        extra_cov = None  # nothing stuck: the configured weights, exactly
    if tension_std_N is None and extra_cov is None:
        return base
    cov = base.cov if tension_std_N is None else dM_cov(robot, tension_std_N)
    if extra_cov is not None:
        cov = cov + np.asarray(extra_cov, dtype=float)
    return weights(cov)


def whiten_residual(diff: FloatArray, whitening: FloatArray) -> FloatArray:
    """Whitened residual (2·n,) of ΔM differences diff (n, 2) with whitening (n, 2, 2) or
    per-unit scalar weights (n,)."""
    d = np.asarray(diff, dtype=float)
    W = np.asarray(whitening, dtype=float)
    if W.ndim == 1:
        return np.asarray((d * W[:, None]).ravel())
    return np.asarray(np.einsum("kab,kb->ka", W, d).ravel())
