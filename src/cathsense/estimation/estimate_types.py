"""The estimator's settings and per-sample result, and the noise and validity helpers.

:class:`EstimatorConfig` (significance, hysteresis and debounce settings),
:class:`ContactEstimate` (one sample's estimate), the baseline and model type names and
``MODEL_STATUSES``; ``dM_noise_std``/``dM_noise_var`` (ΔM's noise from the cable tension
noise) and ``check_sample`` (why a sample is invalid). :mod:`.estimator` re-exports all
of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from cathsense.robot import Robot
from cathsense.util.frozen import fill_frozen
from cathsense.util.types import FloatArray

BaselineMode = Literal["model", "tare", "calibrated"]
BaselineFn = Callable[[FloatArray], FloatArray]  # q (N, 2) -> baseline M (N, 2)
EstimatorModel = Literal["rod", "linear"]
MODEL_STATUSES = ("rod", "rod-onset-linear", "rod-fallback-linear", "linear")


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator.

    tension_noise_N: std of one cable's tension reading (N); sets ΔM's noise.
    false_alarm: probability per unit and sample that noise alone is called
    significant; the χ² (2 dof) entry threshold is −2·ln(false_alarm).
    release_ratio: a significant unit stays so while χ² > release_ratio × entry.
    handover_debounce: samples a more proximal unit must persist before it takes over
    from the reported one. A contact on unit c also loads units 1…c−1, and as it fades
    (or sits near o_(c−1), where unit c reads σ/2 of its torque) unit c falls below its
    release first: without this the contact would be handed to unit c−1 on its way out.
    A real move to a proximal unit is reported this much later (the contact itself is
    never dropped meanwhile).
    debounce: samples a new contacted unit must persist before it is reported.
    release_debounce: samples in a row a significant unit's χ² must stay below its
    release level before the unit is released. One dip below the level is noise at a
    light contact (and the unit would then need the entry level to come back: a contact
    let go while it still touches); a run of them is evidence that it has gone.
    solve_point: run the force-and-point solve for c ≥ 2.
    point_rel_std_max: the point solve's force, contact point and torque about o_(c−1)
    are reported ``observable`` where σ's std is at most this fraction of σ (on a
    straight unit τ ≈ 2N̂/σ, so σ's relative std is the torque's). At a light touch the
    cables' noise leaves σ undetermined: two solves of one sample then differ by about
    one std, and the values are published with ``observable`` False.
    onset_streak: samples in a row a unit's χ² must stay above the entry level before
    the release level (the hysteresis) applies to it. With 1 a single sample above entry
    makes a unit significant until it falls below the release level: a reading with a
    slowly varying bias (a motor stuck in its Coulomb band after a move) then holds a
    false contact for as long as the bias sits between the two levels. The loop uses its
    onset confirmation here; offline the default 1 keeps the compiled batch path.
    """

    tension_noise_N: float = 0.05
    false_alarm: float = 1e-7
    release_ratio: float = 0.25
    handover_debounce: int = 50
    debounce: int = 2
    release_debounce: int = 1
    onset_streak: int = 1
    solve_point: bool = True
    point_rel_std_max: float = 0.1

    def __post_init__(self) -> None:
        if not (self.tension_noise_N > 0 and math.isfinite(self.tension_noise_N)):
            raise ValueError(f"tension_noise_N must be > 0, got {self.tension_noise_N}")
        if not 0 < self.false_alarm < 1:
            raise ValueError(f"false_alarm must lie in (0, 1), got {self.false_alarm}")
        if not 0 < self.release_ratio <= 1:
            raise ValueError(f"release_ratio must lie in (0, 1], got {self.release_ratio}")
        if self.debounce < 1:
            raise ValueError(f"debounce must be >= 1, got {self.debounce}")
        if self.release_debounce < 1:
            raise ValueError(f"release_debounce must be >= 1, got {self.release_debounce}")
        if self.onset_streak < 1:
            raise ValueError(f"onset_streak must be >= 1, got {self.onset_streak}")
        if not (self.point_rel_std_max > 0 and math.isfinite(self.point_rel_std_max)):
            raise ValueError(f"point_rel_std_max must be > 0, got {self.point_rel_std_max}")
        if self.handover_debounce < self.debounce:
            raise ValueError(
                f"handover_debounce must be >= debounce ({self.debounce}), "
                f"got {self.handover_debounce}"
            )

    @property
    def chi2_on(self) -> float:
        return -2.0 * math.log(self.false_alarm)


@dataclass(frozen=True)
class ContactEstimate:
    """One sample's estimate. Arrays: dM (N, 2), chi2 (N,), significant (N,).

    contact_unit is 1-based (0 = none). torque_local (2,) is the article's contact
    torque in frame {c−1}; torque_base (3,) the same in frame {0}. The force
    (3,, frame {0}), contact_s (fraction of unit c), its std contact_s_std and
    torque_origin_base (3,, about o_(c−1), frame {0}) are the point solve's, None where
    it has none (c = 1, or it failed); ``observable`` says that they are determined
    (:func:`point_determined`).
    """

    t_s: float
    valid: bool
    dM: FloatArray
    chi2: FloatArray
    significant: NDArray[np.bool_]
    contact_unit: int = 0
    torque_local: FloatArray = field(default_factory=lambda: np.zeros(2))
    torque_base: FloatArray = field(default_factory=lambda: np.zeros(3))
    observable: bool = False
    force_base: FloatArray | None = None
    contact_s: float | None = None
    contact_s_std: float | None = None
    torque_origin_base: FloatArray | None = None
    # cable friction (only with ``friction=``): a cable sticks near a reversal, so this
    # sample's torque is uncertain; its noise was inflated by the stick interval
    friction_uncertain: bool = False
    # which model's values these are: "rod", "rod-onset-linear" (a contact's first
    # samples, while the rod's first Jacobian is built over ticks: the linear values stand
    # in), "rod-fallback-linear" (a rod hypothesis failed on this sample: its linear values
    # stand in) or "linear"
    model_status: str = "linear"


# the fields streaming_estimate does not set: their defaults
_DEFAULTS = {
    f.name: f.default
    for f in fields(ContactEstimate)
    if f.name not in ("torque_local", "torque_base") and f.default is not f.default_factory
}


def streaming_estimate(
    t_s: float,
    dM: FloatArray,
    chi2: FloatArray,
    significant: NDArray[np.bool_],
    contact_unit: int,
    extra: dict[str, object],
    model_status: str,
    friction_uncertain: bool,
) -> ContactEstimate:
    """A valid sample's :class:`ContactEstimate`, the same as its constructor's, filled
    without the generated frozen ``__init__`` (:func:`cathsense.util.frozen.fill_frozen`):
    the loop rate's path. ``extra``: the contact's fields (ContactEstimate's names); torque_local
    and torque_base are zeros where it has none."""
    d = dict(_DEFAULTS)
    d["t_s"], d["valid"], d["dM"], d["chi2"] = t_s, True, dM, chi2
    d["significant"], d["contact_unit"] = significant, contact_unit
    if extra:
        d.update(extra)
    if "torque_local" not in d:
        d["torque_local"] = np.zeros(2)
    if "torque_base" not in d:
        d["torque_base"] = np.zeros(3)
    d["model_status"], d["friction_uncertain"] = model_status, friction_uncertain
    return fill_frozen(ContactEstimate, d)


def point_determined(sigma: float, sigma_std: float, rel_max: float) -> bool:
    """Whether a point solve at σ with std ``sigma_std`` determines the force, the point
    and the torque about o_(c−1): σ's std at most ``rel_max`` of σ
    (:attr:`EstimatorConfig.point_rel_std_max`)."""
    return math.isfinite(sigma_std) and sigma_std <= rel_max * sigma


def dM_noise_std(robot: Robot, tension_noise_N: float) -> FloatArray:
    """Per-component std of ΔM_k for i.i.d. cable noise: r_k·σ_T·√(3/2); shape (N,)."""
    return robot.hole_radii * tension_noise_N * math.sqrt(1.5)


def dM_noise_var(robot: Robot, tension_std_N: FloatArray) -> FloatArray:
    """Per-component variance of ΔM_k (N,) for per-cable tension std (N, 3) N.

    M_k = r_k Σ_j T_kj v_j with unit vectors v_j; its covariance r_k² Σ_j σ_kj² v_j v_jᵀ
    is taken isotropic with the same trace, r_k² Σ_j σ_kj² / 2 (exact for equal σ_kj
    at 120°, where it is :func:`dM_noise_std` squared). Each σ is floored at 1e-6 N.
    The estimator itself uses the full covariance (:func:`.dm_noise.dM_cov`).
    """
    s = np.maximum(tension_std_N, 1e-6)
    return np.asarray(robot.hole_radii**2 * 0.5 * np.sum(s * s, axis=1), dtype=float)


def check_sample(robot: Robot, q: FloatArray, tensions: FloatArray) -> str | None:
    """Why a sample is invalid, or None. q (N, 2), tensions (N, 3)."""
    if q.shape != (robot.n_units, 2) or tensions.shape != (robot.n_units, 3):
        return "wrong shape"
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(tensions))):
        return "non-finite value"
    if np.any(tensions < 0):
        return "negative tension"
    if np.any(q[:, 1] < -1e-9) or np.any(q[:, 1] > robot.beta_max + 1e-9):
        return "bending angle beyond its limit"
    return None
