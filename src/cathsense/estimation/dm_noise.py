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

import math
from typing import NamedTuple

import numpy as np
from numba import njit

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
    return DMNoise(robot).cov(tension_std_N, floor_N)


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


@njit(cache=True)
def cov_into(r, phi, s, floor, out):  # type: ignore[no-untyped-def]
    """out (N, 2, 2) += r² Σ_j σ_j² v_j v_jᵀ, v = (−sin φ, cos φ), σ floored at ``floor``."""
    for k in range(r.shape[0]):
        r2 = r[k] * r[k]
        for j in range(3):
            sd = max(s[k, j], floor)
            w = r2 * sd * sd
            sn = math.sin(phi[k, j])
            cs = math.cos(phi[k, j])
            out[k, 0, 0] += w * sn * sn
            out[k, 1, 1] += w * cs * cs
            out[k, 0, 1] -= w * sn * cs
        out[k, 1, 0] = out[k, 0, 1]


@njit(cache=True)
def weights_into(C, info, whiten, iso):  # type: ignore[no-untyped-def]
    """Closed forms of each 2 × 2 SPD C (symmetrised in place): its inverse, its inverse's
    square root √M = (M + √det·I)/√(tr + 2√det), 1/√λ_max. Returns the first unit that is
    not positive definite, or −1."""
    for k in range(C.shape[0]):
        a = C[k, 0, 0]
        c = C[k, 1, 1]
        b = 0.5 * (C[k, 0, 1] + C[k, 1, 0])
        C[k, 0, 1] = b
        C[k, 1, 0] = b
        det = a * c - b * b
        if not (math.isfinite(det) and det > 0.0 and a > 0.0):
            return k
        ia = c / det
        ib = -b / det
        ic = a / det
        sq = math.sqrt(max(ia * ic - ib * ib, 0.0))
        t = math.sqrt(ia + ic + 2.0 * sq)
        info[k, 0, 0] = ia
        info[k, 0, 1] = ib
        info[k, 1, 0] = ib
        info[k, 1, 1] = ic
        whiten[k, 0, 0] = (ia + sq) / t
        whiten[k, 0, 1] = ib / t
        whiten[k, 1, 0] = ib / t
        whiten[k, 1, 1] = (ic + sq) / t
        iso[k] = 1.0 / math.sqrt(0.5 * (a + c) + math.hypot(0.5 * (a - c), b))
    return -1


def _weights_of(C: FloatArray) -> DMWeights:
    n = C.shape[0]
    info, whiten, iso = np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty(n)
    bad = weights_into(C, info, whiten, iso)
    if bad >= 0:
        raise ValueError(f"dM covariance of unit {bad + 1} is not positive definite")
    return DMWeights(info, whiten, iso, C)


def weights(cov: FloatArray) -> DMWeights:
    """:class:`DMWeights` of covariances (N, 2, 2), which must be positive definite.

    Raises ValueError naming the unit where one is not.
    """
    return _weights_of(np.array(cov, dtype=np.float64, order="C"))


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


class DMNoise:
    """A robot's ΔM covariances and weights, with its radii and hole angles kept (the loop
    rate's path: compiled, no per-call robot arrays)."""

    def __init__(self, robot: Robot) -> None:
        self.n_units = robot.n_units
        self._r = np.ascontiguousarray(robot.hole_radii, dtype=np.float64)
        self._phi = np.ascontiguousarray(robot.hole_angles, dtype=np.float64)

    def cov(self, tension_std_N: FloatArray, floor_N: float = STD_FLOOR_N) -> FloatArray:
        """:func:`dM_cov`: (N, 2, 2) N²·m² of per-cable tension std (N, 3) N."""
        s = np.ascontiguousarray(tension_std_N, dtype=np.float64)
        if s.shape != (self.n_units, 3):
            raise ValueError(f"tension_std_N: expected shape ({self.n_units}, 3), got {s.shape}")
        out = np.zeros((self.n_units, 2, 2))
        cov_into(self._r, self._phi, s, floor_N, out)
        return out

    def sample_weights(
        self,
        base: DMWeights,
        tension_std_N: FloatArray | None = None,
        extra_cov: FloatArray | None = None,
    ) -> DMWeights:
        """One sample's ΔM weights: ``base`` (the configured noise), or the per-sample
        per-cable std (N, 3) N's covariance (:func:`dM_cov`) in its place, plus an extra
        covariance (N, 2, 2) (a stuck cable's interval, :class:`cathsense.estimation.
        friction.Compensated`). ``base`` itself when neither is given, or when the extra
        covariance is zero (nothing stuck)."""
        if extra_cov is not None and not np.any(extra_cov):
            extra_cov = None
        if tension_std_N is None and extra_cov is None:
            return base
        C = base.cov.copy() if tension_std_N is None else self.cov(tension_std_N)
        if extra_cov is not None:
            C += extra_cov
        return _weights_of(C)


def sample_weights(
    robot: Robot,
    base: DMWeights,
    tension_std_N: FloatArray | None = None,
    extra_cov: FloatArray | None = None,
) -> DMWeights:
    """:meth:`DMNoise.sample_weights` of ``robot``."""
    return DMNoise(robot).sample_weights(base, tension_std_N, extra_cov)


def whiten_residual(diff: FloatArray, whitening: FloatArray) -> FloatArray:
    """Whitened residual (2·n,) of ΔM differences diff (n, 2) with whitening (n, 2, 2) or
    per-unit scalar weights (n,)."""
    d = np.asarray(diff, dtype=float)
    W = np.asarray(whitening, dtype=float)
    if W.ndim == 1:
        return np.asarray((d * W[:, None]).ravel())
    return np.asarray(np.einsum("kab,kb->ka", W, d).ravel())
