"""Model uncertainty for the χ² test: how far the baseline may be off, as a tension std.

The estimator's χ² test (:class:`cathsense.estimation.ContactEstimator`) assumes that
ΔM = M(measured) − M(baseline) is only tension noise. With a baseline from the robot's
description (``model``), ΔM also carries the description's error: a backbone modulus,
hole radius or length off by a few percent shifts the free-space moments the cables
need by as much. That error is systematic, not noise, but a contact test that ignores it
calls it a contact. This module expresses it in the estimator's own currency, an
equivalent per-cable tension std:

- **prior** (:class:`PriorSensitivity`): the description's tolerances (relative rms of
  E_i, r_i, L_i per unit), propagated to first order through the quasi-static free-space
  tensions the *true* robot needs at q, read with the *described* hole radii (what
  ``driving_moments`` does with a measurement). Its (2, 2) covariance per unit is
  reduced to its largest eigenvalue, so the one std per unit the test uses covers the
  worst direction.
- **residual** (:func:`residual_moment_std`): a calibration's residual rms per unit
  (``Calibration.rms_Nm``), which already contains the calibration sweep's tension noise.

:func:`equivalent_tension_std` turns a moment std per unit into the per-cable std (N, 3)
that gives the same ΔM std under :func:`cathsense.estimation.dM_noise_std`'s convention
(std_ΔM,i = r_i·σ_T·√(3/2)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel, driving_moments
from cathsense.util.types import FloatArray

PARAMETERS = ("youngs_modulus", "hole_radius", "length")
FD_STEP = 1e-4  # relative step of the finite differences (the tensions are smooth in it)


@dataclass(frozen=True)
class ModelPrior:
    """Relative rms error of each unit's modulus, hole radius and length (≥ 0)."""

    youngs_modulus_rel: float
    hole_radius_rel: float
    length_rel: float

    def __post_init__(self) -> None:
        for name in ("youngs_modulus_rel", "hole_radius_rel", "length_rel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v}")


class PriorSensitivity:
    """First-order spread of the free-space moments a true robot needs, under a prior.

    moment_cov(q) (N, 2, 2) and moment_std(q) (N,) in N·m, at joint variables q (N, 2).
    """

    def __init__(self, robot: Robot, prior: ModelPrior) -> None:
        self.robot = robot
        self.prior = prior
        self._nominal = QuasiStaticModel(robot)
        stds = (prior.youngs_modulus_rel, prior.hole_radius_rel, prior.length_rel)
        self._perturbed: list[tuple[float, QuasiStaticModel]] = []
        for i in range(robot.n_units):
            for name, std in zip(PARAMETERS, stds, strict=True):
                if std == 0.0:
                    continue
                u = robot.units[i]
                unit = replace(u, **{name: getattr(u, name) * (1.0 + FD_STEP)})
                units = tuple(unit if k == i else v for k, v in enumerate(robot.units))
                self._perturbed.append((std, QuasiStaticModel(replace(robot, units=units))))

    def moment_cov(self, q: FloatArray) -> FloatArray:
        """Covariance (N, 2, 2) of the moments read with the described radii, N²·m²."""
        qa = np.asarray(q, dtype=float)
        m0 = driving_moments(self.robot, self._nominal.tensions(qa))
        cov = np.zeros((self.robot.n_units, 2, 2))
        for std, model in self._perturbed:
            d = (driving_moments(self.robot, model.tensions(qa)) - m0) * (std / FD_STEP)
            cov += d[:, :, None] * d[:, None, :]
        return cov

    def cumulative_cov(self, q: FloatArray) -> FloatArray:
        """Covariance (N, 2, 2) of the cumulative moments S_i = Σ_(k≥i) M_k, N²·m²."""
        qa = np.asarray(q, dtype=float)
        m0 = driving_moments(self.robot, self._nominal.tensions(qa))
        cov = np.zeros((self.robot.n_units, 2, 2))
        for std, model in self._perturbed:
            d = (driving_moments(self.robot, model.tensions(qa)) - m0) * (std / FD_STEP)
            s = cumulative(d)
            cov += s[:, :, None] * s[:, None, :]
        return cov

    def moment_std(self, q: FloatArray) -> FloatArray:
        """Per-unit std (N,) N·m: √ of the largest eigenvalue of :meth:`moment_cov`."""
        ev = np.linalg.eigvalsh(self.moment_cov(q))
        return np.asarray(np.sqrt(np.maximum(ev[:, -1], 0.0)), dtype=np.float64)


def residual_moment_std(rms_Nm: FloatArray) -> FloatArray:
    """A calibration's residual rms per unit (N,) N·m, as the per-unit moment std."""
    r = np.asarray(rms_Nm, dtype=float)
    if not np.all(np.isfinite(r) & (r >= 0)):
        raise ValueError("rms_Nm: expected finite values >= 0")
    return r


def equivalent_tension_std(
    robot: Robot, moment_std_Nm: FloatArray, tension_noise_N: float
) -> FloatArray:
    """Per-cable tension std (N, 3) N: the noise and a per-unit moment std (N,) combined.

    σ_ij = √(σ_T² + (m_i / (r_i·√(3/2)))²), the same for a unit's three cables, so that
    ``dM_noise_std`` of it is √(std_noise,i² + m_i²).
    """
    m = np.asarray(moment_std_Nm, dtype=float)
    eq = m / (robot.hole_radii * math.sqrt(1.5))
    s = np.sqrt(tension_noise_N**2 + eq**2)
    return np.asarray(np.repeat(s[:, None], 3, axis=1), dtype=np.float64)


# --- the cumulative test ------------------------------------------------------------------
# A test that keeps the prior's structure. In the cumulative moments S_i = Σ_(k≥i) ΔM_k a
# contact on unit c leaves S_i = 0 for i > c (PHYSICS.md §4b), and a description error of
# unit i (its K_i κ_i, through E_i and L_i) shows in S_i alone, along its bending
# direction; in ΔM it shows in units i−1 and i. So each S_i is tested against its own 2×2
# covariance: the prior's (rank one per parameter, mostly along one direction) plus the
# noise's. A load across the bending direction then meets only the noise.


def cumulative(dM: FloatArray) -> FloatArray:
    """S_i = Σ_(k≥i) ΔM_k; (..., N, 2) → (..., N, 2)."""
    d = np.asarray(dM, dtype=float)
    return np.asarray(np.flip(np.cumsum(np.flip(d, axis=-2), axis=-2), axis=-2))


def cumulative_cov(moment_cov: FloatArray, dM_var: FloatArray) -> FloatArray:
    """Covariance (N, 2, 2) of S_i from the ΔM_k's: a prior's (N, 2, 2) cross-unit-free
    part is not enough (a parameter moves several units), so pass :meth:`PriorSensitivity.
    cumulative_cov` for the prior, plus the noise of ΔM, independent across units: the
    isotropic variances dM_var (N,), or each unit's covariance (N, 2, 2) (a stuck cable's
    interval widens it along that cable only, :mod:`cathsense.estimation.dm_noise`)."""
    v = np.asarray(dM_var, dtype=float)
    cov = v[:, None, None] * np.eye(2) if v.ndim == 1 else v
    noise = np.flip(np.cumsum(np.flip(cov, axis=0), axis=0), axis=0)
    return np.asarray(moment_cov + noise, dtype=np.float64)


def cumulative_chi2(dM: FloatArray, cov_S: FloatArray) -> FloatArray:
    """χ²_i = S_iᵀ C_i⁻¹ S_i (N,) for ΔM (N, 2) and C (N, 2, 2)."""
    S = cumulative(dM)
    x = np.linalg.solve(cov_S, S[..., None])[..., 0]
    return np.asarray(np.sum(S * x, axis=-1), dtype=np.float64)
