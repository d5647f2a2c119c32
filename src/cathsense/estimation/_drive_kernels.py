"""The drive observer's sample step, compiled (:class:`.drive.DriveObserver`).

Element-wise over the (N, 3) motors; in numpy the step was ~40 small-array operations,
~75 µs a sample on this machine, ~150 µs in the loaded 1 kHz loop (the loop's largest
stage after the estimator). Same operations in the same order.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def drive_step(  # type: ignore[no-untyped-def]
    th, tau, dt, known, have_wbar, have_omega, have_r, mean, bandwidth, stick, jerk_factor,
    resolution, noise_N, c, J, b, tc, sJ, sb, sc, theta, wbar, dt_prev, omega, acc, r,
    last_model_std, out,
):  # fmt: skip
    """One sample of the observer (module docstring of :mod:`.drive`), all arrays (N, 3).

    th, tau: the sample's motor angles and torques; dt: the interval since the last
    valid sample; known: the differences are defined (a previous sample, dt in range);
    have_wbar / have_omega / have_r: the state's wbar (last interval's mean velocity),
    omega (velocity at the last sample), r (load torque estimate) exist; mean: torque
    sampling "mean" (else "instant"). theta, wbar, omega, acc, r: the state, updated in
    place (theta ← th; wbar where known; omega, acc, r always; omega meaningful only where
    known). J, b, tc and sJ, sb, sc: the drive parameters and their 1σ. out (4, N, 3):
    tension, tension std, model std, the drive torque τ_m − r.
    """
    keep = 0.0
    if have_r and known and not math.isinf(bandwidth):
        keep = math.exp(-bandwidth * dt)
    noise = noise_N
    if keep > 0.0:  # a low-pass of white reading noise shrinks its variance
        noise = noise_N * math.sqrt((1.0 - keep) / (1.0 + keep))
    s_th = resolution / math.sqrt(12.0)
    n, m = th.shape
    for i in range(n):
        for j in range(m):
            a = o = inertial = speed = 0.0
            if known:
                wb = (th[i, j] - theta[i, j]) / dt
                if have_wbar:
                    # mean velocities of the last two intervals → velocity and
                    # acceleration at the sample
                    a = 2.0 * (wb - wbar[i, j]) / (dt + dt_prev)
                    o = wb + 0.5 * dt * a
                else:
                    o = wb
                if mean:
                    # the torque is the interval's mean: momentum change over it, its
                    # mean speed
                    w_prev = omega[i, j] if have_omega else o
                    inertial = (o - w_prev) / dt
                    speed = wb
                else:
                    inertial, speed = a, o
                wbar[i, j] = wb
            sig = min(max(speed / stick, -1.0), 1.0)
            u = tau[i, j] - b[i, j] * speed - tc[i, j] * sig - J[i, j] * inertial
            rr = u + (r[i, j] - u) * keep if keep > 0.0 else u
            var = (
                (sJ[i, j] * inertial) ** 2
                + (sb[i, j] * speed) ** 2
                + (sc[i, j] * sig) ** 2
                + (tc[i, j] * (1.0 - abs(sig))) ** 2
            )
            if known:
                jerk = jerk_factor * J[i, j] * (a - acc[i, j])
                var = var + jerk**2
                if resolution > 0:
                    s_w = 2.55 * s_th / dt  # the second-order difference's gain on white noise
                    s_a = 4.58 * s_th / dt**2
                    var = var + (b[i, j] * s_w) ** 2 + (J[i, j] * s_a) ** 2
            else:
                # speed unknown: at least the last sample's uncertainty (its motion terms)
                var = max(var, (last_model_std[i, j] / c) ** 2)
            model_std = c * math.sqrt(var)
            out[0, i, j] = c * rr
            out[1, i, j] = math.hypot(model_std, noise)
            out[2, i, j] = model_std
            out[3, i, j] = tau[i, j] - rr
            theta[i, j] = th[i, j]
            omega[i, j] = o
            acc[i, j] = a
            r[i, j] = rr
    return keep
