"""The streaming estimator's per-sample front end in one compiled call (issue 15).

:func:`detect` is :func:`._cc_kernels.step` (validity, ΔM, χ², uv) fused with the
significance state machine of :meth:`cathsense.estimation.ContactEstimator.update`
(entry level, onset streak, the hysteresis and its release debounce), so that a tick pays
one dispatch and no per-unit Python loop. The arithmetic is :func:`._cc_kernels.delta_into`
itself, so ΔM and χ² are bit-identical to the separate calls.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cathsense.estimation._cc_kernels import STATUS_OK, delta_into, sample_status
from cathsense.estimation.dm_noise import cov_into, weights_into

BAD_STD = -2  # std_weights: a std that is not finite and >= 0

# rows of the significance state (4, N) int64
ROW_ON = 0  # significant
ROW_HELD = 1  # confirmed: held down to the release level (the hysteresis applies)
ROW_BELOW = 2  # samples in a row below the release level
ROW_STREAK = 3  # samples in a row above the entry level

# the settings (5,) float: χ² entry and release levels, release_debounce, onset_streak,
# and whether the baseline is the free-space model (1.0) or ``baseline``
SET_ON, SET_OFF, SET_RELEASE, SET_STREAK, SET_MODEL = 0, 1, 2, 3, 4


def robot_constants(
    beta_max: np.ndarray, r: np.ndarray, K_over_L: np.ndarray, phi: np.ndarray
) -> np.ndarray:
    """The robot's constants of :func:`detect` in one array (N, 6): β_max, the hole radius,
    K/L and the three hole angles per unit."""
    return np.ascontiguousarray(np.column_stack([beta_max, r, K_over_L, phi]), dtype=np.float64)


def settings(
    chi2_on: float, chi2_off: float, release_debounce: int, onset_streak: int, use_model: bool
) -> np.ndarray:
    """:func:`detect`'s settings (5,) (SET_*)."""
    return np.array([chi2_on, chi2_off, release_debounce, onset_streak, 1.0 if use_model else 0.0])


@njit(cache=True)
def detect(q, T, consts, settings, baseline, info, state, uv, dM, chi2, sig):  # type: ignore[no-untyped-def]
    """One sample, written in place: ΔM (N, 2), χ² (N,), uv (N, 2), significant (N,) bool.

    Returns the most distal significant unit, 1-based (0: none), or −status for an
    invalid sample (a _cc_kernels STATUS_* code; the outputs are then not written).
    consts (N, 6): :func:`robot_constants`; settings (5,): :func:`settings`; baseline
    (N, 2) where the free-space model is not the baseline; info (N, 2, 2) ΔM's
    information per unit. The state (4, N) (rows ROW_*) is advanced in place, only for a
    valid sample.
    """
    n = q.shape[0]
    status = sample_status(q, T, consts[:, 0])
    if status != STATUS_OK:
        return -status
    use_model = settings[SET_MODEL] != 0.0
    delta_into(
        q, T, consts[:, 1], consts[:, 3:6], consts[:, 2], baseline, use_model, info, uv, dM,
        chi2,
    )  # fmt: skip
    chi2_on = settings[SET_ON]
    chi2_off = settings[SET_OFF]
    raw = 0
    for i in range(n):
        x = chi2[i]
        streak = state[ROW_STREAK, i] + 1 if x > chi2_on else 0
        state[ROW_STREAK, i] = streak
        if state[ROW_ON, i] != 0 and state[ROW_HELD, i] != 0:
            below = state[ROW_BELOW, i] + 1 if x <= chi2_off else 0
            state[ROW_BELOW, i] = below
            on = below < settings[SET_RELEASE]
            held = on
        else:
            on = x > chi2_on
            state[ROW_BELOW, i] = 0
            held = on and streak >= settings[SET_STREAK]
        state[ROW_ON, i] = 1 if on else 0
        state[ROW_HELD, i] = 1 if held else 0
        sig[i] = on
        if on:
            raw = i + 1
    return raw


@njit(cache=True)
def std_weights(sd, r, phi, floor, cov, info, whiten, iso):  # type: ignore[no-untyped-def]
    """A per-sample tension std (N, 3)'s ΔM weights, in place: the covariance
    (:func:`.dm_noise.cov_into`, each σ floored at ``floor``) and its information,
    whitening and isotropic whitening (:func:`.dm_noise.weights_into`), as
    :meth:`.dm_noise.DMNoise.sample_weights` computes them. Returns −1, BAD_STD where a
    std is not finite and ≥ 0 (nothing written), or the first unit whose covariance is
    not positive definite."""
    for k in range(sd.shape[0]):
        for j in range(sd.shape[1]):
            v = sd[k, j]
            if not (math.isfinite(v) and v >= 0.0):
                return BAD_STD
    cov[:] = 0.0
    cov_into(r, phi, sd, floor, cov)
    return weights_into(cov, info, whiten, iso)
