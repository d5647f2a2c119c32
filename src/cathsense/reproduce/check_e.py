"""Check E (PHYSICS.md §6): the article's bench experiment, in simulation.

Motors hold with elastic cables; a point force ramps 0 → 60 N·mm at a known point with
0.5 % tension noise, read through the motor model against the model baseline. The
estimator sees motor angles and torques only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cathsense.estimation import (
    ConstantCurvatureObservation,
    ContactEstimator,
    EstimatorConfig,
    bind_observation,
    dM_noise_std,
    solve_force_at_point,
)
from cathsense.estimation.rod_model import RodModel
from cathsense.estimation.rod_solve import solve_force
from cathsense.kinematics import forward, joints_from_motor_angles, motor_angles
from cathsense.reproduce._common import (
    HEADLINE,
    NMM,
    ROD_ELEMENTS,
    Progress,
    noop,
    normal_force_dir,
    pct,
)
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.statics import QuasiStaticModel, driving_moments, motor_torques_from_tensions

E_PHASES = [((0.0, 30.0), 1.0), ((0.0, 30.0), 0.6), ((60.0, 50.0), 1.0)]
E_READS = 16
E_PRETENSION_N = 5.0  # the bench's minimum cable tension: no cable may go slack at 60 N·mm
E_RAMP_NMM = np.linspace(0.0, 60.0, 13)


def check_E(
    robot: Robot, options: SimOptions, progress: Progress = noop, seed: int = 5
) -> dict[str, Any]:
    """Motors hold, elastic cables, force ramp 0→60 N·mm, 0.5 % tension noise, model baseline.

    The estimator reads motor angles and motor torques only. A single unit does not
    observe a point force's torque about o_0 from the cables alone; with the contact
    point known (the bench fixture's position) the force is observable, and that is
    the figure scored. The article's contact torque is reported beside it.
    """
    rng = np.random.default_rng(seed)
    sim = Simulator(robot, options)
    model = QuasiStaticModel(robot)
    pre = QuasiStaticModel(robot, min_tension=E_PRETENSION_N)
    cc = ConstantCurvatureObservation(robot)
    rod = RodModel(robot, ROD_ELEMENTS)
    phases: list[dict[str, Any]] = []
    for (a_deg, b_deg), sigma in E_PHASES:
        q0 = np.radians(np.array([[a_deg, b_deg]]))
        theta = motor_angles(robot, q0, pre.tensions(q0))
        c = 0
        d, p = normal_force_dir(robot, q0, c, sigma, angle=0.0)
        lever = float(np.linalg.norm(np.cross(p - forward(robot, q0)[c, :3, 3], d)))
        rows: list[dict[str, Any]] = []
        for tau in E_RAMP_NMM:
            F = tau * NMM / lever * d
            res = sim.solve_motors(theta, loads=(PointLoad(c, sigma, force=F),) if tau > 0 else ())
            # each ramp step is read E_READS times through the motor model and averaged
            # (16 ms at 1 kHz on a quasi-static ramp), as a bench acquisition would
            T_read = res.tensions_N * (
                1.0 + rng.normal(0.0, 0.005, (E_READS, *res.tensions_N.shape))
            )
            tau_motor = motor_torques_from_tensions(robot, T_read).mean(axis=0)
            T_est = robot.actuation.tension_from_torque(tau_motor)
            q_est = joints_from_motor_angles(robot, theta, T_est)
            dM = driving_moments(robot, T_est) - model.moments(q_est)
            truth = res.loads[0].torque_about_unit_base_Nm[c] if tau > 0 else np.zeros(3)
            frames, uv, sens = bind_observation(robot, cc, q_est)
            noise_N = 0.005 * float(T_est.mean()) / math.sqrt(E_READS)
            std = dM_noise_std(robot, noise_N)
            known = solve_force_at_point(sens, frames, uv, robot.lengths, dM, c, sigma, std)
            est = ContactEstimator(
                robot, EstimatorConfig(debounce=1, tension_noise_N=noise_N), model="linear"
            )
            e = est.update(q_est, T_est)
            cc_known = known.torque_origin_base
            if tau > 0:  # the same known-point hypothesis on the rod model, from the linear one
                known_rod = solve_force(
                    rod, q_est, T_est, dM, c, std, known.force_base, sigma, sigma_known=True
                ).torque_base
            else:
                known_rod = cc_known
            row = {
                "applied_Nmm": float(tau),
                "truth_torque_origin_Nmm": (truth / NMM).tolist(),
                "known_point_Nmm": (known_rod / NMM).tolist(),
                "cc-mean_known_point_Nmm": (cc_known / NMM).tolist(),
                "article_Nmm": (e.torque_base / NMM).tolist(),
                "contact_unit": e.contact_unit,
            }
            if tau > 0:
                tn = float(np.linalg.norm(truth))
                row["known_point_error_pct"] = pct(float(np.linalg.norm(known_rod - truth)), tn)
                row["cc-mean_known_point_error_pct"] = pct(
                    float(np.linalg.norm(cc_known - truth)), tn
                )
                row["article_error_pct"] = pct(float(np.linalg.norm(e.torque_base - truth)), tn)
            rows.append(row)
            progress(1)
        phases.append({"q_deg": [a_deg, b_deg], "sigma": sigma, "rows": rows})

    # errors are scored relative to the full-scale 60 N·mm over the ramp, as a bench would,
    # and relative to the reading itself at the top of the ramp
    def per_phase(key: str) -> list[float]:
        out = []
        for ph in phases:
            r = [x for x in ph["rows"] if x["applied_Nmm"] > 0]
            fs = max(float(np.linalg.norm(x["truth_torque_origin_Nmm"])) for x in r)
            err = [np.linalg.norm(np.subtract(x[key], x["truth_torque_origin_Nmm"])) for x in r]
            out.append(float(max(err)) / fs * 100)
        return out

    rod_phases = per_phase("known_point_Nmm")
    return {
        "max_error_pct": max(rod_phases),
        "model": HEADLINE,
        "per_phase_pct_full_scale": rod_phases,
        "cc-mean_per_phase_pct_full_scale": per_phase("cc-mean_known_point_Nmm"),
        "article_error_pct": max(
            x.get("article_error_pct", 0.0) for ph in phases for x in ph["rows"]
        ),
        "cases": phases,
    }
