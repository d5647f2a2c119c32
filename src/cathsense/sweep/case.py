"""One sweep case: sample, perturb the robot, simulate the contact, estimate, score.

Case k of a sweep draws everything from ``np.random.default_rng([seed, k])`` in a fixed
order, and its simulator solve starts cold, so a case's row depends only on (spec, k):
not on the worker, the chunking or the executor.

The reference simulator is reached through :func:`simulate_contact` only. It holds what
the sweep's ``[reference] hold`` says: the cable lengths (default; what a position-controlled
robot holds, :func:`cathsense.reproduce.holds.solve_cables_held`) or each end disk's axis
(the simulator's own ``joints`` hold). The two differ once the backbone twists.

A case is a contact held as a real one is (:mod:`cathsense.sweep.press`): the robot
approaches the contact pose in free space, moving the contact point into the contact
(so each cable slides in the direction of the press, and its capstan friction acts),
then holds the contact for ``[contact] hold_ms`` at 1 kHz, every sample with its own
noise. The estimator runs over all the samples; its estimate at the end is scored.
``[contact] free_fraction`` of the cases make no contact (``unit_true = 0``): false alarms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cathsense.kinematics import arc_points, forward
from cathsense.robot import Robot
from cathsense.sweep.lab import perturbed_robot, robot_of_case
from cathsense.sweep.spec import SweepSpec
from cathsense.util.types import FloatArray

__all__ = ["Truth", "columns", "perturbed_robot", "run_case", "run_cases", "simulate_contact"]

# [friction] mu acts on the cables (motor side T_end·exp(μΘλ), cathsense.sweep.press)
FRICTION_APPLIED = True


@dataclass(frozen=True)
class Truth:
    """What the simulator says happened: loaded and free end tensions (N, 3) N (the same
    without contact), torque about o_(c−1) (3,) N·m, force (3,) N, point (3,) m, frame {0}."""

    tensions_N: FloatArray
    free_tensions_N: FloatArray
    torque_Nm: FloatArray
    force_N: FloatArray
    point_m: FloatArray


def simulate_contact(
    robot: Robot,
    q: FloatArray,
    unit: int,
    sigma: float,
    force_N: FloatArray,
    moment_Nm: FloatArray,
    hold: str = "cables",
    contact: bool = True,
) -> Truth:
    """Adapter to the reference simulator: q (N, 2) held, one point load on ``unit``
    (0-based) at arc fraction sigma, force/moment (3,) in {0}; ``contact=False``: free only.

    hold: ``"cables"`` holds every cable's length at q (both solves), ``"end-disk"`` each
    end disk's axis (``Simulator.solve_joints``). Raises cathsense.sim.SimulationError
    when a solve fails, cathsense.reproduce.holds.HoldError when the cable hold does not
    converge."""
    from cathsense.sim import PointLoad, Simulator

    sim = Simulator(robot)
    load = PointLoad(unit, sigma, force=force_N, moment=moment_Nm)
    # free solve first (its constant-curvature guess is nearly exact), then the loaded solve
    # warm from it: 30 vs 36 ms a case and fewer non-converged solves than a cold loaded solve
    if hold == "cables":
        from cathsense.reproduce.holds import solve_cables_held

        # a fresh simulator has nothing to warm from, so the free solve is cold; free, the
        # cable lengths encode the end-disk q to ~2e-8 rad, so it is one joints solve
        free = solve_cables_held(sim, q)
        res = solve_cables_held(sim, q, (load,)) if contact else free
    elif hold == "end-disk":
        free = sim.solve_joints(q, warm=False)
        res = sim.solve_joints(q, loads=(load,), warm=True) if contact else free
    else:
        raise ValueError(f"hold: expected 'cables' or 'end-disk', got {hold!r}")
    if not contact:
        z = np.zeros(3)
        return Truth(free.tensions_N, free.tensions_N, z, z, z)
    rep = res.loads[0]
    return Truth(
        tensions_N=res.tensions_N,
        free_tensions_N=free.tensions_N,
        torque_Nm=rep.torque_about_unit_base_Nm[unit],
        force_N=rep.force_N,
        point_m=rep.point_m,
    )


def columns(n_units: int) -> list[str]:
    """CSV columns of a sweep over an n_units robot, in order."""
    per_unit = [
        f"{name}_{i}"
        for name in ("dE_rel", "dr_rel", "dL_rel", "alpha_deg", "beta_deg")
        for i in range(1, n_units + 1)
    ]
    return [
        "case",
        "status",
        "message",
        "robot",
        "noise_N",
        *per_unit,
        "mu",
        "mu_applied",
        "mu_fit",
        "calibration_note",
        "kind",
        "hold",
        "observation",
        "baseline",
        "hold_ms",
        "tension_std_eff_N",
        "unit_true",
        "sigma_true",
        "torque_true_Nmm",
        "angle_deg",
        "unit_est",
        "unit_ok",
        "observable",
        "chi2_max",
        "friction_uncertain",
        "torque_est_Nmm",
        "torque_err_rel",
        "torque_err_Nmm",
        "article_torque_err_rel",
        "force_err_rel",
        "sigma_est",
        "point_err_mm",
        "point_err_rel_L",
        "sigma_err",
    ]


def _norm(v: FloatArray) -> float:
    return float(np.linalg.norm(v))


def run_case(spec: SweepSpec, k: int) -> dict[str, Any]:
    """Row of case k (see :func:`columns`); floats that do not apply are NaN."""
    from cathsense.sweep.press import Press, estimate_press, simulate_press

    robot = spec.robot
    n = robot.n_units
    tr, lab = robot_of_case(spec, k)
    rng = np.random.default_rng([spec.seed, k])
    # fixed draw order: changing it changes every sweep's results
    contact = bool(rng.random() >= spec.contact_free_fraction)
    unit = int(spec.contact_unit.sample(rng)) - 1
    sigma = spec.contact_sigma.sample(rng)
    torque_Nmm = spec.contact_torque_Nmm.sample(rng)
    angle = math.radians(spec.contact_angle_deg.sample(rng))
    alpha = spec.alpha_deg.sample(rng, n)
    beta = spec.beta_deg.sample(rng, n)
    state0 = rng.uniform(-1.0, 1.0, (n, 3))  # the cables' capstan state before the approach
    n_app, n_hold = spec.contact_approach_samples, spec.contact_hold_ms
    e_app = rng.standard_normal((n_app + 1, n, 3))
    e_hold = rng.standard_normal((n_hold, n, 3))
    e_tare = rng.standard_normal((n_hold, n, 3))

    row: dict[str, Any] = dict.fromkeys(columns(n), math.nan)
    row.update(case=k, status="ok", message="", robot=tr.group, noise_N=tr.noise_N, mu=tr.mu)
    row.update(mu_applied=FRICTION_APPLIED, kind=spec.contact_kind, calibration_note="")
    row.update(unit_true=unit + 1 if contact else 0, baseline=spec.estimator_baseline)
    row.update(hold=spec.reference_hold, observation=spec.estimator_observation)
    row.update(hold_ms=n_hold)
    row.update(sigma_true=sigma, torque_true_Nmm=torque_Nmm if contact else 0.0)
    row.update(angle_deg=math.degrees(angle))
    for i in range(n):
        row[f"dE_rel_{i + 1}"] = float(tr.dE[i])
        row[f"dr_rel_{i + 1}"] = float(tr.dr[i])
        row[f"dL_rel_{i + 1}"] = float(tr.dL[i])
        row[f"alpha_deg_{i + 1}"] = float(alpha[i])
        row[f"beta_deg_{i + 1}"] = float(beta[i])
    row.update(unit_est=0, unit_ok=False, observable=False, friction_uncertain=False)
    if lab is not None:
        row["calibration_note"] = lab.note
        fr = None if lab.calibration is None else lab.calibration.friction
        row["mu_fit"] = math.nan if fr is None else fr.mu
        if lab.calibration is None:
            row.update(status="calibration_failed", message=lab.note)
            return row

    true_robot = tr.robot
    q = np.stack([np.radians(alpha), np.radians(beta)], axis=1)
    frames = forward(true_robot, q)
    tau = torque_Nmm * 1e-3
    force, moment = np.zeros(3), np.zeros(3)
    # the force's direction, normal to the (constant-curvature) backbone; the approach moves
    # the contact point against it (also in a contact-free case, which never touches)
    P = arc_points(true_robot, q, unit, np.array([sigma]), frames)[0]
    d = math.cos(angle) * P[:3, 0] + math.sin(angle) * P[:3, 1]
    if spec.contact_kind == "force":
        # scaled so its torque about o_(c−1) has the sampled magnitude
        lever = _norm(np.cross(P[:3, 3] - frames[unit][:3, 3], d))
        force = tau / lever * d
    else:
        sigma = 1.0
        row["sigma_true"] = sigma
        R = frames[unit][:3, :3]  # frame {c−1}: the moment lies ⊥ z_(c−1)
        moment = tau * (math.cos(angle) * R[:, 0] + math.sin(angle) * R[:, 1])

    from cathsense.reproduce.holds import HoldError
    from cathsense.sim import SimulationError

    try:
        truth = simulate_contact(
            true_robot, q, unit, sigma, force, moment, spec.reference_hold, contact
        )
    except (SimulationError, HoldError, np.linalg.LinAlgError) as exc:
        # a singular secant Jacobian is a cable hold that failed too
        row.update(status="sim_failed", message=str(exc).replace("\n", " "))
        return row
    press = Press(q, unit, sigma, d, moment, spec.contact_kind)
    readings = simulate_press(spec, tr, press, truth, state0, e_app, e_hold, e_tare)
    e, std_eff = estimate_press(spec, lab, readings)
    row["tension_std_eff_N"] = std_eff
    row.update(unit_est=e.contact_unit, unit_ok=e.contact_unit == (unit + 1 if contact else 0))
    row.update(observable=bool(e.observable), chi2_max=float(np.max(e.chi2)))
    row["friction_uncertain"] = bool(e.friction_uncertain)
    if spec.contact_kind == "moment":
        best: FloatArray | None = e.torque_base  # the article's hypothesis is the truth here
    else:
        best = e.torque_origin_base
    row["torque_est_Nmm"] = 1e3 * _norm(best if best is not None else e.torque_base)
    if not contact or e.contact_unit != unit + 1:
        return row
    t_true = truth.torque_Nm
    row["article_torque_err_rel"] = _norm(e.torque_base - t_true) / _norm(t_true)
    if best is not None:
        row["torque_err_rel"] = _norm(best - t_true) / _norm(t_true)
        row["torque_err_Nmm"] = 1e3 * _norm(best - t_true)
    if spec.contact_kind == "force" and e.observable:
        assert e.force_base is not None and e.contact_s is not None
        row["force_err_rel"] = _norm(e.force_base - truth.force_N) / _norm(truth.force_N)
        row["sigma_est"] = float(e.contact_s)
        p_est = arc_points(robot, q, unit, np.array([e.contact_s]))[0, :3, 3]
        row["point_err_mm"] = 1e3 * _norm(p_est - truth.point_m)
        row["point_err_rel_L"] = row["point_err_mm"] / (1e3 * float(robot.lengths[unit]))
        # the position along the unit, as a fraction of its length
        row["sigma_err"] = abs(float(e.contact_s) - sigma)
    return row


def run_cases(spec: SweepSpec, first: int, stop: int) -> list[dict[str, Any]]:
    """Rows of cases first … stop−1."""
    return [run_case(spec, k) for k in range(first, stop)]
