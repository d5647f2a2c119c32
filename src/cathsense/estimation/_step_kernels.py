"""The streaming estimator's per-sample front end in one compiled call (issue 15).

:func:`detect` is :func:`._cc_kernels.step` (validity, ΔM, χ², uv) fused with the
significance state machine of :meth:`cathsense.estimation.ContactEstimator.update`
(entry level, onset streak, the hysteresis and its release debounce), so that a tick pays
one dispatch and no per-unit Python loop. The arithmetic is :func:`._cc_kernels.delta_into`
itself, so ΔM and χ² are bit-identical to the separate calls.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cathsense.estimation._cc_kernels import STATUS_OK, delta_into, sample_status

# rows of the significance state (4, N) int64
ROW_ON = 0  # significant
ROW_HELD = 1  # confirmed: held down to the release level (the hysteresis applies)
ROW_BELOW = 2  # samples in a row below the release level
ROW_STREAK = 3  # samples in a row above the entry level


@njit(cache=True)
def detect(  # type: ignore[no-untyped-def]
    q, T, beta_max, r, phi, K_over_L, baseline, use_model, info, state, chi2_on, chi2_off,
    release_debounce, onset_streak,
):  # fmt: skip
    """One sample: (status, raw, ΔM (N, 2), χ² (N,), uv (N, 2), significant (N,) bool).

    raw: the most distal significant unit, 1-based (0: none). The state (4, N) (rows
    ROW_*) is advanced in place, only for a valid sample (status STATUS_OK); an invalid
    one returns zeros and leaves it as it was.
    """
    n = q.shape[0]
    dM = np.zeros((n, 2))
    chi2 = np.zeros(n)
    uv = np.zeros((n, 2))
    sig = np.zeros(n, dtype=np.bool_)
    status = sample_status(q, T, beta_max)
    if status != STATUS_OK:
        return status, 0, dM, chi2, uv, sig
    delta_into(q, T, r, phi, K_over_L, baseline, use_model, info, uv, dM, chi2)
    raw = 0
    for i in range(n):
        x = chi2[i]
        streak = state[ROW_STREAK, i] + 1 if x > chi2_on else 0
        state[ROW_STREAK, i] = streak
        if state[ROW_ON, i] != 0 and state[ROW_HELD, i] != 0:
            below = state[ROW_BELOW, i] + 1 if x <= chi2_off else 0
            state[ROW_BELOW, i] = below
            on = below < release_debounce
            held = on
        else:
            on = x > chi2_on
            state[ROW_BELOW, i] = 0
            held = on and streak >= onset_streak
        state[ROW_ON, i] = 1 if on else 0
        state[ROW_HELD, i] = 1 if held else 0
        sig[i] = on
        if on:
            raw = i + 1
    return status, raw, dM, chi2, uv, sig
