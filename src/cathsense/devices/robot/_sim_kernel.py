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


@njit(cache=True)
def _sign(x: float) -> float:
    """np.sign of a float (0 at 0)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0 * x  # 0, or NaN for NaN (as np.sign)


@njit(cache=True)
def split_motor(
    th0: float,
    om0: float,
    ref0: float,
    v_ref: float,
    load0: float,
    load_rate: float,
    sub: np.ndarray,
    n_sub: int,
    kp: float,
    kd: float,
    inertia: float,
    coulomb: float,
    limit: float,
    dt: float,
) -> tuple[float, float, float]:
    """One motor over one step in ``n_sub`` pieces, each exact for its own regime (linear
    or saturated, sliding or stuck); a motor whose velocity crosses zero in a piece stops
    there. θ_ref = ref0 + v_ref·t and the load load0 + load_rate·t over the step. Returns
    θ, ω and ∫τ_m dt over the step. sub (20,): the piece's linear map Φ (row-major), Γ₀,
    Γ₁, the rows (2, 4) of ∫(θ, ω) dt, then the saturated map's Φ[0, 1], Φ[1, 1], Γ₀."""
    p00, p01, p10, p11 = sub[0], sub[1], sub[2], sub[3]
    g0, g1, q0, q1 = sub[4], sub[5], sub[6], sub[7]
    r00, r01, r02, r03 = sub[8], sub[9], sub[10], sub[11]
    r10, r11, r12, r13 = sub[12], sub[13], sub[14], sub[15]
    s01, s11, sg0, sg1 = sub[16], sub[17], sub[18], sub[19]
    h = dt / n_sub
    th, om = th0, om0
    tau_int = 0.0
    u1 = (kp * v_ref - load_rate) / inertia
    for k in range(n_sub):
        ref = ref0 + v_ref * (k * h)
        load = load0 + load_rate * (k * h)
        tau_pd = kp * (ref - th) - kd * om
        sat = abs(tau_pd) > limit
        tau = min(max(tau_pd, -limit), limit)
        # the friction regime: a moving motor's friction opposes ω; one at rest (a creep
        # below 1 nrad/s) sticks while the net torque lies within ±τ_c (with the band's
        # edge: a sliding approach ends on it), else breaks away in its direction
        net = tau - load
        rest = abs(om) <= REST_RAD_S
        stuck = rest and abs(net) <= coulomb * BAND and coulomb > 0.0
        s = (0.0 if stuck else _sign(net)) if rest else _sign(om)
        fr = coulomb * s
        u_l = (kp * ref - load - fr) / inertia
        u_s = (tau - load - load_rate * (0.5 * h) - fr) / inertia
        if sat:
            th_n = th + s01 * om + sg0 * u_s
            om_n = s11 * om + sg1 * u_s
            tau_int = tau_int + tau * h
        else:
            th_n = p00 * th + p01 * om + g0 * u_l + q0 * u1
            om_n = p10 * th + p11 * om + g1 * u_l + q1 * u1
            if stuck:
                i_th, i_om = th * h, 0.0
            else:
                i_th = r00 * th + r01 * om + r02 * u_l + r03 * u1
                i_om = r10 * th + r11 * om + r12 * u_l + r13 * u1
            i_ref = ref * h + 0.5 * v_ref * h * h
            tau_int = tau_int + (kp * (i_ref - i_th) - kd * i_om)
        # friction only decelerates: a sign change of ω ends the slide (stick check next)
        if s != 0.0 and _sign(om_n) != s and coulomb > 0.0:
            om_n = 0.0
        if stuck:
            om = 0.0
        else:
            th, om = th_n, om_n
    return th, om, tau_int


@njit(cache=True)
def motor_step(
    theta: np.ndarray,
    omega: np.ndarray,
    ref: np.ndarray,
    ref_p: np.ndarray,
    rate: np.ndarray,
    tau_int: np.ndarray,
    tau_load: np.ndarray,
    T_a: np.ndarray,
    theta_a: np.ndarray,
    K: np.ndarray,
    coef: np.ndarray,
    sub: np.ndarray,
    n_sub: int,
    drum_radius: float,
    tension_per_torque_den: float,
    carry_max: float,
    kp: float,
    kd: float,
    inertia: float,
    coulomb: float,
    limit: float,
    dt: float,
    profiling: bool,
    ramp: bool,
    reset_int: bool,
    work: np.ndarray,
) -> tuple[bool, bool]:
    """The sim backend's whole motor step, in place (SimRobot._step: its docstring).

    (N, 3) C-contiguous: theta, omega (advanced), ref (the set-point), ref_p (the profiled
    reference, moved towards ref at ``rate``), tau_int (∫τ_m dt since the read: the
    step's added, or only the step's with ``reset_int``), tau_load (written: the load
    torque over the step, from the answer T_a at theta_a carried on by K (3N, 3N), each
    angle's offset clipped to ±carry_max; torque = T·ρ/(η·G), the denominator given);
    work (7, 3N) scratch. Returns (still profiling, split: the step took the pieces).
    """
    M = theta.size
    th0, om0 = theta.reshape(M), omega.reshape(M)
    rf, rp, rt = ref.reshape(M), ref_p.reshape(M), rate.reshape(M)
    ti, tl = tau_int.reshape(M), tau_load.reshape(M)
    ta, tha = T_a.reshape(M), theta_a.reshape(M)
    d_th, load_rate, ref0, out_th, out_om, out_ti, v_ref = (
        work[0], work[1], work[2], work[3], work[4], work[5], work[6],
    )  # fmt: skip
    for m in range(M):
        d_th[m] = min(max(th0[m] - tha[m], -carry_max), carry_max)
    for i in range(M):
        kd_th, k_om = 0.0, 0.0
        for j in range(M):
            kd_th += K[i, j] * d_th[j]
            k_om += K[i, j] * om0[j]
        tl[i] = (ta[i] + kd_th) * drum_radius / tension_per_torque_den
        load_rate[i] = k_om * drum_radius / tension_per_torque_den
    for m in range(M):
        ref0[m] = rp[m]
    if profiling:  # once θ_ref has arrived it stays (until the next command)
        arrived = True
        for m in range(M):
            step = max(rt[m] * dt, 1e-15)
            if not abs(rf[m] - rp[m]) <= step * (1 + 1e-9):
                arrived = False
        for m in range(M):
            if arrived:
                rp[m] = rf[m]
            else:
                step = max(rt[m] * dt, 1e-15)
                rp[m] = rp[m] + min(max(rf[m] - rp[m], -step), step)
        profiling = not arrived
    if not ramp:  # a step: the profile generator's jumps, held over each step
        for m in range(M):
            ref0[m] = rp[m]
    for m in range(M):
        v_ref[m] = (rp[m] - ref0[m]) / dt
    done = fast_step(
        th0, om0, ref0, rp, tl, load_rate, coef, kp, kd, inertia, coulomb, limit, dt,
        out_th, out_om, out_ti,
    )  # fmt: skip
    if not done:  # a motor saturated, reversed, stopped or broke loose mid-step
        for m in range(M):
            out_th[m], out_om[m], out_ti[m] = split_motor(
                th0[m], om0[m], ref0[m], v_ref[m], tl[m], load_rate[m], sub, n_sub,
                kp, kd, inertia, coulomb, limit, dt,
            )  # fmt: skip
    for m in range(M):
        th0[m], om0[m] = out_th[m], out_om[m]
        ti[m] = (0.0 if reset_int else ti[m]) + out_ti[m]
    return profiling, not done
