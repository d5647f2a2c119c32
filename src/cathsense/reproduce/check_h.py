"""Check H (issue 9): E's bench protocol with cable friction, with and without compensation.

The reference simulator's motors hold with capstan friction (static = kinetic μ,
:mod:`cathsense.sim.friction`) is the plant. For μ = 0.1 and 0.2:

1. **Calibration.** A free back-and-forth sweep (six bending planes, β 5°→55°→5°) is
   simulated and read like the bench (0.5 % tension noise through the motor model);
   :func:`cathsense.estimation.calibration.fit_calibration` identifies μ (and the
   stiffness scale, reported only).
2. **E's protocol, with motion.** E's three phases (article-1unit, motors hold,
   point-force ramp 0 → 60 N·mm at a known point, 0.5 % noise, model baseline).
   A held ramp barely moves the cables, so sgn(ṡ) would be whatever the load's
   deflection makes it. Here the unit approaches the fixture while pressing: β
   rises by E_H_APPROACH_DEG over the ramp after a pre-roll without load, so each
   cable's sliding direction is defined. The estimator derives it from successive
   samples' joint variables (:class:`cathsense.estimation.friction.FrictionState`),
   as the runtime does; it never sees the plant's friction state. Once a cable's
   direction is known, q is re-read from the motor angles with the stretch of both cable
   segments (T_motor outside, the compensated T_end inside:
   :func:`cathsense.estimation.friction.stretch_tension`).
3. The torque about o_0 with the contact point known (E's scored figure) is computed
   from the motor-side tensions uncompensated, compensated with the identified μ,
   and compensated with the true μ. Errors are relative to the phase's full scale,
   as in E. Samples where the compensation reports a sticking cable are counted and
   scored separately (the estimator marks them uncertain). A unit with some cables
   sticking is read uncompensated as a whole
   (:func:`cathsense.estimation.friction.unit_policy`).

The 'kinematic' plant's cables carry T_end over their whole length (friction at the
drum), which the estimator's two-segment re-read of q does not model: even the true μ
leaves 10–20 % there, and the identified μ is biased high. It is a diagnostic, not scored.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from cathsense.estimation import (
    ConstantCurvatureObservation,
    bind_observation,
    dM_noise_std,
    solve_force_at_point,
)
from cathsense.estimation.calibration import fit_calibration
from cathsense.estimation.friction import (
    CapstanFriction,
    FrictionCompensation,
    FrictionState,
    plant_motor_tensions,
    stretch_tension,
)
from cathsense.kinematics import forward, joints_from_motor_angles, motor_angles
from cathsense.reproduce._common import NMM, Progress, noop, normal_force_dir
from cathsense.reproduce.check_e import E_PHASES, E_PRETENSION_N, E_READS
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, SimResult, Simulator
from cathsense.statics import QuasiStaticModel, driving_moments, motor_torques_from_tensions

H_MUS = (0.1, 0.2)
PLANTS = ("sim", "kinematic")
H_TARGET_PCT = 4.0  # μ = 0.2, compensated
E_H_APPROACH_DEG = 16.0  # β travel over the ramp
E_H_PREROLL_DEG = 8.0  # β travel before the load starts, so every direction is defined
E_H_PREROLL_STEPS = 4
E_H_RAMP_NMM = np.linspace(0.0, 60.0, 13)
SWEEP_PLANES_DEG = (0.0, 60.0, 120.0, 180.0, 240.0, 300.0)
SWEEP_BETA_DEG = (5.0, 55.0)
SWEEP_STEPS = 16  # per leg
NOISE = 0.005


def _read(robot: Robot, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Motor-side tensions read E_READS times through the motor model, averaged."""
    T_read = T * (1.0 + rng.normal(0.0, NOISE, (E_READS, *T.shape)))
    tau = motor_torques_from_tensions(robot, T_read).mean(axis=0)
    return np.asarray(robot.actuation.tension_from_torque(tau), dtype=float)


def _plant(
    robot: Robot,
    options: SimOptions,
    plant: str,
    thetas: list[np.ndarray],
    loads: list[tuple[PointLoad, ...]],
) -> tuple[list[SimResult], np.ndarray]:
    """Solve a trajectory of motors holds: results and motor-side tensions (K, N, 3).

    plant "sim": the reference simulator's own capstan friction (stateful motors hold).
    plant "kinematic": the frictionless motors hold, with the capstan law applied to its
    tensions by the sliding direction of the shape actually taken (the geometric pull of
    each cable), stick modelled by :func:`plant_motor_tensions`.
    """
    mu = options.friction_mu_kinetic
    if plant == "kinematic":
        options = replace(options, friction_mu_static=0.0, friction_mu_kinetic=0.0)
    sim = Simulator(robot, options)
    out: list[SimResult] = []
    prev = None
    for th, ld in zip(thetas, loads, strict=True):
        res = sim.solve_motors(th, loads=ld, previous=prev)
        prev = res.friction
        out.append(res)
    if plant == "sim":
        T_m = np.array([r.friction.tension_motor_N for r in out if r.friction is not None])
    else:
        T_m, _ = plant_motor_tensions(
            robot,
            np.array([r.q for r in out]),
            np.array([r.tensions_N for r in out]),
            mu,
            options.shaft_wrap_rad,
            state0=1.0,
        )
    return out, T_m


def _sweep(
    robot: Robot, options: SimOptions, plant: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The simulated free back-and-forth sweep: q (T, 1, 2) read, motor tensions (T, 1, 3)."""
    pre = QuasiStaticModel(robot, min_tension=E_PRETENSION_N)
    lo, hi = SWEEP_BETA_DEG
    legs = np.concatenate([np.linspace(lo, hi, SWEEP_STEPS), np.linspace(hi, lo, SWEEP_STEPS)])
    thetas = []
    for a in SWEEP_PLANES_DEG:
        for b in legs:
            q = np.radians(np.array([[a, b]]))
            thetas.append(motor_angles(robot, q, pre.tensions(q)))
    _, T_m = _plant(robot, options, plant, thetas, [()] * len(thetas))
    T_est = np.array([_read(robot, T, rng) for T in T_m])
    q_est = np.array(
        [joints_from_motor_angles(robot, th, T) for th, T in zip(thetas, T_est, strict=True)]
    )
    return q_est, T_est


def _phase(
    robot: Robot,
    options: SimOptions,
    q0_deg: tuple[float, float],
    sigma: float,
    comps: dict[str, FrictionCompensation | None],
    plant: str,
    rng: np.random.Generator,
) -> dict[str, Any]:
    model = QuasiStaticModel(robot)
    pre = QuasiStaticModel(robot, min_tension=E_PRETENSION_N)
    cc = ConstantCurvatureObservation(robot)
    a_deg, b_deg = q0_deg
    c = 0
    n_ramp = E_H_RAMP_NMM.size
    b_start = b_deg - E_H_APPROACH_DEG - E_H_PREROLL_DEG
    betas = np.concatenate(
        [
            np.linspace(b_start, b_deg - E_H_APPROACH_DEG, E_H_PREROLL_STEPS, endpoint=False),
            np.linspace(b_deg - E_H_APPROACH_DEG, b_deg, n_ramp),
        ]
    )
    taus = np.concatenate([np.zeros(E_H_PREROLL_STEPS), E_H_RAMP_NMM])
    states = {k: FrictionState(robot, v) for k, v in comps.items() if v is not None}
    thetas: list[np.ndarray] = []
    loads: list[tuple[PointLoad, ...]] = []
    for b, tau in zip(betas, taus, strict=True):
        q = np.radians(np.array([[a_deg, b]]))
        thetas.append(motor_angles(robot, q, pre.tensions(q)))
        d, p = normal_force_dir(robot, q, c, sigma, angle=0.0)
        lever = float(np.linalg.norm(np.cross(p - forward(robot, q)[c, :3, 3], d)))
        loads.append((PointLoad(c, sigma, force=tau * NMM / lever * d),) if tau > 0 else ())
    results, T_m = _plant(robot, options, plant, thetas, loads)
    rows: list[dict[str, Any]] = []
    for k, (b, tau) in enumerate(zip(betas, taus, strict=True)):
        res, theta = results[k], thetas[k]
        T_est = _read(robot, T_m[k], rng)
        q_est = joints_from_motor_angles(robot, theta, T_est)
        truth = res.loads[0].torque_about_unit_base_Nm[c] if tau > 0 else np.zeros(3)
        noise_N = NOISE * float(T_est.mean()) / math.sqrt(E_READS)
        row: dict[str, Any] = {
            "beta_deg": float(b),
            "applied_Nmm": float(tau),
            "truth_torque_origin_Nmm": (truth / NMM).tolist(),
            "plant_mode": None if res.friction is None else res.friction.mode.ravel().tolist(),
        }
        for name in comps:
            T_use, extra = T_est, np.zeros_like(T_est)
            sticking = False
            q_use = q_est
            if name in states:
                out = states[name].step(q_est, T_est)
                T_use, extra, sticking = out.tensions_N, out.extra_std_N, out.sticking
                # the cable inside the robot carries T_end, not T_motor: re-read q from the
                # stretch of both segments once the direction is known
                q_use = joints_from_motor_angles(robot, theta, stretch_tension(robot, T_est, T_use))
            dM = driving_moments(robot, T_use) - model.moments(q_use)
            std = np.sqrt(
                dM_noise_std(robot, noise_N) ** 2 + robot.hole_radii**2 * np.sum(extra**2, 1)
            )
            frames, uv, sens = bind_observation(robot, cc, q_use)
            known = solve_force_at_point(sens, frames, uv, robot.lengths, dM, c, sigma, std)
            row[f"{name}_Nmm"] = (known.torque_origin_base / NMM).tolist()
            row[f"{name}_uncertain"] = bool(sticking)
        rows.append(row)
    return {"q_deg": [a_deg, b_deg], "sigma": sigma, "rows": rows}


def _phase_error(ph: dict[str, Any], name: str, certain_only: bool) -> float | None:
    r = [x for x in ph["rows"] if x["applied_Nmm"] > 0]
    fs = max(float(np.linalg.norm(x["truth_torque_origin_Nmm"])) for x in r)
    errs = [
        float(np.linalg.norm(np.subtract(x[f"{name}_Nmm"], x["truth_torque_origin_Nmm"]))) / fs
        for x in r
        if not (certain_only and x[f"{name}_uncertain"])
    ]
    return 100.0 * max(errs) if errs else None


def check_H(
    robot: Robot, options: SimOptions, progress: Progress = noop, seed: int = 9
) -> dict[str, Any]:
    """E's protocol under cable friction μ = 0.1, 0.2; see the module docstring."""
    by_plant: dict[str, Any] = {}
    for plant in PLANTS:
        rng = np.random.default_rng(seed)
        by_mu: dict[str, Any] = {}
        by_plant[plant] = by_mu
        for mu in H_MUS:
            opt = replace(options, friction_mu_static=mu, friction_mu_kinetic=mu)
            q_sw, T_sw = _sweep(robot, opt, plant, rng)
            cal = fit_calibration(
                robot, q_sw, T_sw, friction=True, stiffness=True, shaft_wrap_rad=opt.shaft_wrap_rad
            )
            assert cal.friction is not None and cal.stiffness_scale is not None
            progress(1)
            comps: dict[str, FrictionCompensation | None] = {
                "uncompensated": None,
                "compensated": cal.friction_compensation(),
                "true_mu": FrictionCompensation(CapstanFriction(mu), opt.shaft_wrap_rad),
            }
            phases = []
            for q0, sigma in E_PHASES:
                phases.append(_phase(robot, opt, q0, sigma, comps, plant, rng))
                progress(1)
            summary: dict[str, Any] = {}
            for name in comps:
                summary[f"{name}_pct"] = [_phase_error(ph, name, False) for ph in phases]
                summary[f"{name}_certain_pct"] = [_phase_error(ph, name, True) for ph in phases]
                summary[f"{name}_uncertain_rows"] = sum(
                    x[f"{name}_uncertain"]
                    for ph in phases
                    for x in ph["rows"]
                    if x["applied_Nmm"] > 0
                )
            # the safety target: the identified μ never makes a phase worse than none
            summary["compensated_not_worse"] = all(
                c is None or u is None or c <= u + 1e-9
                for c, u in zip(
                    summary["compensated_pct"], summary["uncompensated_pct"], strict=True
                )
            )
            by_mu[f"{mu:g}"] = {
                "mu": mu,
                "mu_identified": cal.friction.mu,
                "mu_identified_std": cal.friction.mu_std,
                "mu_error_pct": 100.0 * abs(cal.friction.mu - mu) / mu,
                "stiffness_scale": cal.stiffness_scale.tolist(),
                "sweep_samples": int(q_sw.shape[0]),
                "calibration_quality": cal.quality,
                **summary,
                "max_compensated_pct": max(x for x in summary["compensated_pct"] if x is not None),
                "max_uncompensated_pct": max(
                    x for x in summary["uncompensated_pct"] if x is not None
                ),
                "cases": phases,
            }
    top = by_plant["sim"][f"{max(H_MUS):g}"]
    kin = by_plant["kinematic"][f"{max(H_MUS):g}"]
    return {
        "max_error_pct": top["max_compensated_pct"],
        "uncompensated_error_pct": top["max_uncompensated_pct"],
        "kinematic_plant_error_pct": kin["max_compensated_pct"],
        "kinematic_plant_uncompensated_error_pct": kin["max_uncompensated_pct"],
        "by_plant": by_plant,
    }


def describe(r: dict[str, Any]) -> str:
    """report.md's paragraph for H: both plants, both μ, with and without compensation."""
    parts = [
        "E's protocol with cable friction, the unit approaching the fixture while pressing "
        "(so each cable's sliding direction is defined), μ identified by the calibration "
        "from a simulated back-and-forth sweep. Max error % of full scale (uncompensated → "
        "compensated with the identified μ; rows where a cable sticks count as uncertain):"
    ]
    for plant, by_mu in r.get("by_plant", {}).items():
        for mu, v in by_mu.items():
            parts.append(
                f"plant {plant}, μ = {mu}: identified μ = {v['mu_identified']:.3f} "
                f"± {v['mu_identified_std']:.3f}; uncompensated {v['max_uncompensated_pct']:.1f} "
                f"→ compensated {v['max_compensated_pct']:.1f} (true μ: "
                f"{max(x for x in v['true_mu_pct'] if x is not None):.1f}); "
                f"{v['compensated_uncertain_rows']} uncertain rows"
                f"{'' if v['compensated_not_worse'] else '; WORSE than uncompensated'}."
            )
    parts.append(
        "Plant 'sim' is the reference simulator's capstan (its sliding state follows each "
        "cable's slip through its holes); plant 'kinematic' applies the capstan law to the "
        "frictionless simulator with the sliding direction of the shape actually taken. The target "
        f"(≤ {H_TARGET_PCT:.0f} % at μ = 0.2) is scored on plant 'sim'."
    )
    return " ".join(parts)
