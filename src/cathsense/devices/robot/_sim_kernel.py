"""The sim backend's exact motor step for the common case, compiled (it runs every 0.5 ms
in the loop's thread; as numpy expressions on (N, 3) arrays it cost ~0.5 ms a step).

:func:`fast_step` advances every motor one step when none saturates, reverses, stops or
breaks loose within it (the exact maps of :mod:`cathsense.devices.robot.sim`); it returns
False when one does, and the caller then splits the step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BAND = 1.0 + 1e-6  # the Coulomb band's edge tolerance (a sliding approach ends on it)
REST_RAD_S = 1e-9  # a creep below this is rest


@njit(cache=True)
def fast_step(
    th0: np.ndarray,
    om0: np.ndarray,
    ref0: np.ndarray,
    ref: np.ndarray,
    load: np.ndarray,
    load_rate: np.ndarray,
    coef: np.ndarray,
    kp: float,
    kd: float,
    inertia: float,
    coulomb: float,
    limit: float,
    dt: float,
    th: np.ndarray,
    om: np.ndarray,
    tau_int: np.ndarray,
) -> bool:
    """Flat (M,) arrays; coef (16,): Φ row 0, Γ₀[0], Γ₁[0], Φ row 1, Γ₀[1], Γ₁[1], and the
    two rows of ∫(θ, ω) dt. Writes th, om, tau_int; False: the step needs splitting."""
    a, b, c, d, e, f, g, h = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5], coef[6], coef[7]
    i1, i2, i3, i4 = coef[8], coef[9], coef[10], coef[11]
    k1, k2, k3, k4 = coef[12], coef[13], coef[14], coef[15]
    for m in range(th0.size):
        v = (ref[m] - ref0[m]) / dt
        tau_pd = kp * (ref0[m] - th0[m]) - kd * om0[m]
        if abs(tau_pd) > limit:
            return False
        net = tau_pd - load[m]
        rest = abs(om0[m]) <= REST_RAD_S
        stuck = coulomb > 0.0 and rest and abs(net) <= coulomb * BAND
        if stuck:
            th[m], om[m] = th0[m], 0.0
            i_th, i_om = th0[m] * dt, 0.0
        else:
            s = math.copysign(1.0, net) if rest else math.copysign(1.0, om0[m])
            if rest and net == 0.0:
                s = 0.0
            u0 = (kp * ref0[m] - load[m] - coulomb * s) / inertia
            u1 = (kp * v - load_rate[m]) / inertia
            th[m] = a * th0[m] + b * om0[m] + c * u0 + d * u1
            om[m] = e * th0[m] + f * om0[m] + g * u0 + h * u1
            i_th = i1 * th0[m] + i2 * om0[m] + i3 * u0 + i4 * u1
            i_om = k1 * th0[m] + k2 * om0[m] + k3 * u0 + k4 * u1
            if coulomb > 0.0 and s != 0.0 and (om[m] == 0.0 or math.copysign(1.0, om[m]) != s):
                return False  # reversed or stopped mid-step
        tau_int[m] = kp * (ref0[m] * dt + 0.5 * v * dt * dt - i_th) - kd * i_om
        tau_end = kp * (ref[m] - th[m]) - kd * om[m]
        if abs(tau_end) > limit:
            return False
        if stuck and abs(tau_end - load[m] - load_rate[m] * dt) > coulomb * BAND:
            return False  # pulled loose mid-step
    return True
