"""The `calibrated` baseline: friction, stiffness and a residual model, fitted from free motion.

From a recorded contact-free sweep (back and forth over the workspace) the fit
identifies, in this order:

1. **Cable friction μ** from the hysteresis between pulling and releasing. Per unit,
   the compensated driving moment M_i(μ) = r_i Σ_j T_ij·e^(−μΘ_ij d_ij)·e_ij, with
   d = ±1 the sliding direction (:mod:`cathsense.estimation.friction`), must be a
   function g_i(q) of the joint variables alone, g unknown (it absorbs every stiffness
   or geometry error). μ is what makes the up and down legs' moments agree at the same
   q, so it needs reversals; samples where a cable sticks are left out. The moments,
   not the tensions: friction on a motor-driven plant also shifts a unit's three
   tensions together, by direction, and that common mode carries no moment. q is
   re-read with both cable segments' stretch as μ converges.
2. **Stiffness per unit.** With the tensions compensated, free space gives
   Σ_(k≥i) M̂_k = c_i·K_i κ̂_i (−sin α̂_i, cos α̂_i). What is identifiable is c_i, and
   it is *not* K_i alone: the joint variables are themselves computed from the motor
   angles with the described hole radius r̂, and the moments with r̂ too, so for a true
   (K, r) the ratio read is c_i = (K_i/K̂_i)·(r̂_i/r_i)² (from motor angles; a
   shape-sensed q would give (K_i/K̂_i)·(r̂_i/r_i)). K_i and r_i are not separately
   identifiable from tensions and motor angles in free space. We apply c_i as a
   correction to K_i and keep r̂_i; a hole-radius error then leaves a scale error
   r̂_i/r_i on contact torques that only a known load (a bench fixture) can reveal.
3. **Residual baseline**: M_k(q) ≈ M_model,k(q; c) + B_k·φ(q), φ(q) = (1, u_1, v_1, …),
   absorbing what remains to first order, and a constant offset (sensor bias).

0. **Drive** (optional, from motor angles and torques in time order): each motor's J, b
   and τ_c (:mod:`cathsense.estimation.drive_fit`); the tensions the later steps fit are
   then read through that drive model (:class:`cathsense.estimation.drive.DriveObserver`).

The fitted result, its use by the estimator and its file format are
:mod:`cathsense.estimation.calibration_result` (re-exported here).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from cathsense.estimation.calibration_result import (
    FORMAT,
    READABLE_VERSIONS,
    VERSION,
    Calibration,
    CalibrationError,
    FrictionFit,
    features,
    load_calibration,
)
from cathsense.estimation.drive import DriveObserver
from cathsense.estimation.drive_fit import DriveFit, DriveFitError, fit_drive
from cathsense.estimation.friction import (
    STICK,
    cable_wrap,
    pull_directions,
    reread_joints,
    stick_travel_m,
)
from cathsense.kinematics import uv_from_q
from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel, driving_moments
from cathsense.statics.quasistatic import elastic_moments, unit_to_cumulative
from cathsense.util.types import FloatArray

# identification thresholds (documented in docs/friction.md)
MU_PRIOR = 0.3  # μ assumed for the first stick-exclusion band, before μ is known
MIN_WRAP_RAD = math.radians(2.0)  # a sweep whose cables never wrap more cannot show μ
MIN_FREE_FRACTION = 0.02  # share of the friction signal not explained by q alone
MAX_MU_STD = 0.02
MU_ITERATIONS = 6  # Gauss–Newton steps of the moment fit (3–4 settle to MU_TOL)
MU_TOL = 1e-4
MIN_BEND_RAD = math.radians(5.0)  # a unit never bent further has no identifiable stiffness
MAX_SCALE_STD = 0.05


# --- the fit -----------------------------------------------------------------------------


def fit_friction(
    robot: Robot,
    q: FloatArray,
    tensions: FloatArray,
    shaft_wrap_rad: float = 0.0,
    own_fraction: float = 1.0,
    band_m: float | None = None,
    q_from_motor_tension: bool = True,
) -> tuple[FrictionFit, NDArray[np.int8], FloatArray]:
    """Identify μ from a free sweep: q (T, N, 2), motor-side tensions (T, N, 3).

    Per unit, the compensated driving moment M_i(μ) = r_i Σ_j T_ij e^(−μΘ_ij d_ij) e_ij
    must be a function of the pose alone in free space, M_i(μ) = g_i(q). Its common mode
    is invisible there: on a motor-driven plant friction also shifts the three tensions
    of a unit together, depending on the direction, and a per-cable fit of log T reads
    that shift as μ. Linearised about the current μ₀, M_i(μ₀) = g_i(q) + (μ − μ₀)·X_i
    with X_i = r_i Σ_j Θ_ij d_ij T_ij e^(−μ₀Θ_ij d_ij) e_ij; g is removed by a local
    linear fit in pose space (Robinson's double residual) and μ − μ₀ regressed;
    Gauss–Newton steps until μ settles.

    q_from_motor_tension: q was read from the motor angles with T_motor (the runtime's
    reading). Then each step also re-reads q with both cable segments' stretch
    (:func:`cathsense.estimation.friction.reread_joints`): the reading otherwise misplaces
    the pose by a direction-dependent amount, which is read as μ too.

    Returns the fit, the direction codes (T, N, 3) used (0 = left out, sticking) and the
    joint variables (T, N, 2) re-read (q itself without ``q_from_motor_tension``).
    Raises CalibrationError when the sweep cannot show μ.
    """
    wrap = cable_wrap(robot, q, shaft_wrap_rad, own_fraction)
    if float(wrap.max()) < MIN_WRAP_RAD:
        raise CalibrationError(
            "free-motion sweep does not excite the cable friction: the cables never wrap "
            f"more than {math.degrees(float(wrap.max())):.2f}° "
            f"(need {math.degrees(MIN_WRAP_RAD):.0f}°); bend the units"
        )
    n_t, n = q.shape[0], robot.n_units
    n_p = 2 * n + 1  # local linear model in pose space: offset + (u, v) per unit
    k = 4 * n_p
    if n_t < k:
        raise CalibrationError(
            f"free-motion sweep has {n_t} samples: too few to separate friction from the "
            f"shape (need at least {k})"
        )
    mu = MU_PRIOR
    q_use = q
    fit: FrictionFit | None = None
    d = np.zeros(tensions.shape, dtype=np.int8)
    for _ in range(MU_ITERATIONS):
        wrap = cable_wrap(robot, q_use, shaft_wrap_rad, own_fraction)
        band: Any = band_m
        if band is None:
            band = np.maximum(stick_travel_m(robot, tensions, max(mu, 0.02) * 1.5, wrap), 20e-6)
        d, rev = pull_directions(robot, q_use, band)
        reversals = int(rev.sum())
        if reversals == 0:
            raise CalibrationError(
                "free-motion sweep does not excite the cable friction: no cable ever reverses "
                "its direction, so pulling and releasing are never compared (μ not "
                "identifiable); sweep back and forth"
            )
        uv = uv_from_q(q_use).reshape(n_t, -1)
        _, nbr = cKDTree(uv).query(uv, k)  # neighbours in pose space, both directions
        A = np.concatenate([np.ones((n_t, k, 1)), uv[nbr] - uv[:, None, :]], axis=2)
        # a unit's moment is usable where its three cables slide
        sliding = np.all((d != STICK) & (tensions > 0), axis=2)  # (T, N)
        T_comp = tensions * np.exp(-mu * wrap * d)
        Y = driving_moments(robot, T_comp)  # (T, N, 2)
        X = driving_moments(robot, T_comp * wrap * d)
        rx_all, ry_all = [], []
        for i in range(n):
            w = sliding[nbr, i].astype(float)  # (T, k)
            P = np.linalg.pinv(A * w[..., None], rcond=1e-9)[:, 0, :]  # (T, k): local offset
            rows = sliding[:, i]
            for c in range(2):
                fx = np.einsum("tk,tk->t", P, X[nbr, i, c] * w)
                fy = np.einsum("tk,tk->t", P, Y[nbr, i, c] * w)
                rx_all.append((X[:, i, c] - fx)[rows])
                ry_all.append((Y[:, i, c] - fy)[rows])
        rx, ry = np.concatenate(rx_all), np.concatenate(ry_all)
        sxx, sxy = float(rx @ rx), float(rx @ ry)
        x2 = float(np.sum(X[sliding] ** 2))
        if x2 == 0.0 or sxx < MIN_FREE_FRACTION * x2:
            raise CalibrationError(
                "free-motion sweep does not excite the cable friction: the sliding direction "
                "is (almost) a function of the pose, so friction cannot be told from the "
                "shape; revisit the same poses in both directions"
            )
        step = sxy / sxx
        res = ry - step * rx
        s2 = float(res @ res) / max(res.size - 1, 1) * k / (k - n_p)
        mu_prev, mu = mu, mu + step
        fit = FrictionFit(
            max(mu, 0.0),
            math.sqrt(s2 / sxx),
            shaft_wrap_rad,
            own_fraction,
            reversals,
            int((d == STICK).any(axis=(1, 2)).sum()),
            math.sqrt(s2),
        )
        if q_from_motor_tension:
            q_use = reread_joints(robot, q, tensions, tensions * np.exp(-mu * wrap * d))
        if abs(mu - mu_prev) < MU_TOL:
            break
    assert fit is not None
    if fit.mu_std > MAX_MU_STD:
        raise CalibrationError(
            f"free-motion sweep does not excite the cable friction enough: μ = {fit.mu:.3f} "
            f"± {fit.mu_std:.3f} (need ± {MAX_MU_STD}); sweep longer or with more reversals"
        )
    return fit, d, q_use


def fit_stiffness(
    robot: Robot, q: FloatArray, tensions_end: FloatArray, rows: NDArray[np.bool_] | None = None
) -> tuple[FloatArray, FloatArray]:
    """Stiffness scales c_i ± std (N,) from compensated free-space tensions (T, N, 3).

    rows (T, N): the samples usable for unit i (every cable that crosses it sliding).
    """
    if rows is None:
        rows = np.ones(q.shape[:2], dtype=bool)
    S_meas = unit_to_cumulative(driving_moments(robot, tensions_end))  # (T, N, 2)
    model = QuasiStaticModel(robot)
    S_model = unit_to_cumulative(np.stack([model.moments(qk) for qk in q]))
    E = elastic_moments(robot, q)  # K_i κ_i e_i, the part c_i scales
    other = S_model - E  # gravity, unscaled
    scale = np.ones(robot.n_units)
    std = np.zeros(robot.n_units)
    for i in range(robot.n_units):
        bent = float(q[:, i, 1].max())
        if bent < MIN_BEND_RAD:
            raise CalibrationError(
                f"free-motion sweep does not excite unit {i + 1}: it never bends beyond "
                f"{math.degrees(bent):.1f}° (need {math.degrees(MIN_BEND_RAD):.0f}°), so its "
                f"stiffness K_{i + 1} is not identifiable"
            )
        e = E[rows[:, i], i].reshape(-1)
        y = (S_meas[rows[:, i], i] - other[rows[:, i], i]).reshape(-1)
        ee = float(e @ e)
        c = float(e @ y) / ee
        r = y - c * e
        scale[i] = c
        std[i] = math.sqrt(float(r @ r) / max(r.size - 1, 1) / ee)
        if std[i] > MAX_SCALE_STD:
            raise CalibrationError(
                f"free-motion sweep does not excite unit {i + 1} enough: its stiffness scale "
                f"is {c:.3f} ± {std[i]:.3f} (need ± {MAX_SCALE_STD}); bend it further"
            )
    return scale, std


def fit_calibration(
    robot: Robot,
    q: ArrayLike,
    tensions: ArrayLike,
    friction: bool = False,
    stiffness: bool = False,
    shaft_wrap_rad: float = 0.0,
    own_fraction: float = 1.0,
    band_m: float | None = None,
    q_from_motor_tension: bool = True,
    drive_log: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    drive_pool: str = "all",
) -> Calibration:
    """Fit from free motion: q (T, N, 2), motor-side tensions (T, N, 3), in time order.

    drive_log: (t_s (T,), motor_rad (T, N, 3), torque_Nm (T, N, 3)) of the same samples:
    identify the drives first (pooled per ``drive_pool``) and fit the rest on the tensions
    read through them.

    friction: identify μ (needs reversals); stiffness: identify c_i (needs every unit
    bent). The residual baseline is always fitted, on top of both.
    q_from_motor_tension: q was read from the motor angles with the motor-side tensions
    (the runtime's reading); with friction, stiffness and residual are then fitted on q
    re-read with the compensated tensions (:func:`fit_friction`).
    """
    qa = np.asarray(q, dtype=float)
    T = np.asarray(tensions, dtype=float)
    n_f = 2 * robot.n_units + 1
    if qa.ndim != 3 or qa.shape[0] < 3 * n_f:
        raise CalibrationError(
            f"free-motion sweep has {qa.shape[0] if qa.ndim == 3 else 0} samples; "
            f"need at least {3 * n_f} for {n_f} parameters per unit"
        )
    if qa.shape[1:] != (robot.n_units, 2) or T.shape != (qa.shape[0], robot.n_units, 3):
        raise CalibrationError(
            f"free-motion sweep: expected q (T, {robot.n_units}, 2) and tensions "
            f"(T, {robot.n_units}, 3), got {qa.shape} and {T.shape}"
        )
    quality: dict[str, Any] = {"samples_in": int(qa.shape[0])}
    drive: DriveFit | None = None
    if drive_log is not None:
        t_s, th, tau = (np.asarray(x, dtype=float) for x in drive_log)
        try:
            drive = fit_drive(robot, t_s, th, tau, qa, pool=drive_pool)
        except DriveFitError as exc:
            raise CalibrationError(str(exc)) from None
        obs = DriveObserver(drive.params(), robot.actuation)
        T = np.stack([obs.update(float(t_s[k]), th[k], tau[k]).tension_N for k in range(len(t_s))])
        quality["drive_residual_Nmm"] = float(drive.residual_Nm.max() * 1e3)
    fr: FrictionFit | None = None
    n = robot.n_units
    rows = np.ones((qa.shape[0], n), dtype=bool)
    T_end = T
    if friction:
        fr, d, qa = fit_friction(
            robot, qa, T, shaft_wrap_rad, own_fraction, band_m, q_from_motor_tension
        )
        comp = fr.compensation()
        wrap = comp.wrap(robot, qa)
        T_end = comp.capstan.end_tension(T, wrap, d.astype(float))
        # unit i reads the cables of units i…N: use a sample for it where all of them slide
        slides = np.all(d != STICK, axis=2)  # (T, N)
        rows = np.flip(np.cumprod(np.flip(slides, axis=1), axis=1), axis=1).astype(bool)
        quality["samples_used_per_unit"] = rows.sum(axis=0).tolist()
    for i in range(n):
        if rows[:, i].sum() < 3 * n_f:
            raise CalibrationError(
                f"free-motion sweep has only {int(rows[:, i].sum())} samples where every cable "
                f"crossing unit {i + 1} slides; need at least {3 * n_f}: sweep further "
                "between reversals"
            )
    Phi = features(qa)  # (T, F)
    s = np.linalg.svd(Phi[:, 1:] - Phi[:, 1:].mean(axis=0), compute_uv=False)
    if s[-1] < 1e-6 * max(s[0], 1e-300) or s[0] == 0:
        raise CalibrationError(
            "free-motion sweep does not excite every joint direction (u_i and v_i of "
            "every unit must vary independently): move every unit in two planes"
        )
    scale: FloatArray | None = None
    scale_std: FloatArray | None = None
    fitted = robot
    if stiffness:
        scale, scale_std = fit_stiffness(robot, qa, T_end, rows)
        fitted = Calibration(robot.name, np.zeros((n, 2, n_f)), np.zeros(1), 0,
                             scale).corrected_robot(robot)  # fmt: skip
    model = QuasiStaticModel(fitted)
    resid = driving_moments(robot, T_end) - np.stack([model.moments(x) for x in qa])  # (T, N, 2)
    B = np.zeros((n, 2, n_f))
    rms = np.zeros(n)
    before = np.zeros(n)
    for i in range(n):
        Pi, Yi = Phi[rows[:, i]], resid[rows[:, i], i]  # (T_i, F), (T_i, 2)
        coef, *_ = np.linalg.lstsq(Pi, Yi, rcond=None)  # (F, 2)
        B[i] = coef.T
        rms[i] = math.sqrt(float(np.mean((Pi @ coef - Yi) ** 2)))
        before[i] = math.sqrt(float(np.mean(Yi**2)))
    quality["residual_before_Nmm"] = (before * 1e3).tolist()
    quality["residual_after_Nmm"] = (rms * 1e3).tolist()
    return Calibration(
        robot.name, B, rms, int(qa.shape[0]), scale, scale_std, fr, VERSION, quality, drive
    )


__all__ = [
    "FORMAT",
    "MAX_MU_STD",
    "MAX_SCALE_STD",
    "MIN_BEND_RAD",
    "MIN_FREE_FRACTION",
    "MIN_WRAP_RAD",
    "MU_ITERATIONS",
    "MU_PRIOR",
    "MU_TOL",
    "READABLE_VERSIONS",
    "VERSION",
    "Calibration",
    "CalibrationError",
    "FrictionFit",
    "features",
    "fit_calibration",
    "fit_friction",
    "fit_stiffness",
    "load_calibration",
]
