"""One sweep case: sample, perturb the robot, simulate the contact, estimate, score.

Case k of a sweep draws everything from ``np.random.default_rng([seed, k])`` in a fixed
order, and its simulator solve starts cold, so a case's row depends only on (spec, k):
not on the worker, the chunking or the executor.

The reference simulator is reached through :func:`simulate_contact` only, so swapping
the simulator (or adding friction once it supports it) is one change. It holds what the
sweep's ``[reference] hold`` says: the cable lengths (default; what a position-controlled
robot holds, :func:`cathsense.reproduce.holds.solve_cables_held`) or each end disk's axis
(the simulator's own ``joints`` hold). The two differ once the backbone twists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cathsense.estimation import (
    ContactEstimate,
    ContactEstimator,
    EstimatorConfig,
    ObservationModel,
    dM_noise_std,
)
from cathsense.estimation.rod_model import RodModel
from cathsense.kinematics import arc_points, forward
from cathsense.robot import Robot
from cathsense.sweep.spec import SweepSpec

FloatArray = NDArray[np.float64]
FRICTION_APPLIED = False  # the simulator has no cable/contact friction yet (see docs/sweep.md)


@dataclass(frozen=True)
class Truth:
    """What the simulator says happened: tensions (N, 3) N, tare tensions (N, 3) N or None,
    torque about o_(c−1) (3,) N·m, force (3,) N, point (3,) m, all in frame {0}."""

    tensions_N: FloatArray
    tare_tensions_N: FloatArray | None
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
    tare: bool,
    hold: str = "cables",
) -> Truth:
    """Adapter to the reference simulator: q (N, 2) held, one point load on ``unit``
    (0-based) at arc fraction sigma, force/moment (3,) in {0}.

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
        res = solve_cables_held(sim, q, (load,))
    elif hold == "end-disk":
        free = sim.solve_joints(q, warm=False)
        res = sim.solve_joints(q, loads=(load,), warm=True)
    else:
        raise ValueError(f"hold: expected 'cables' or 'end-disk', got {hold!r}")
    rep = res.loads[0]
    tare_T = free.tensions_N if tare else None
    return Truth(
        tensions_N=res.tensions_N,
        tare_tensions_N=tare_T,
        torque_Nm=rep.torque_about_unit_base_Nm[unit],
        force_N=rep.force_N,
        point_m=rep.point_m,
    )


def perturbed_robot(robot: Robot, dE: FloatArray, dr: FloatArray, dL: FloatArray) -> Robot:
    """The 'true' robot: each unit's modulus, hole radius and length scaled by (1 + d·) (N,)."""
    units = tuple(
        replace(
            u,
            youngs_modulus=u.youngs_modulus * (1.0 + float(dE[i])),
            hole_radius=u.hole_radius * (1.0 + float(dr[i])),
            length=u.length * (1.0 + float(dL[i])),
        )
        for i, u in enumerate(robot.units)
    )
    return replace(robot, units=units)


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
        "noise_N",
        *per_unit,
        "mu",
        "mu_applied",
        "kind",
        "hold",
        "observation",
        "unit_true",
        "sigma_true",
        "torque_true_Nmm",
        "angle_deg",
        "unit_est",
        "unit_ok",
        "observable",
        "chi2_max",
        "torque_est_Nmm",
        "torque_err_rel",
        "torque_err_Nmm",
        "article_torque_err_rel",
        "force_err_rel",
        "sigma_est",
        "point_err_mm",
    ]


@dataclass(frozen=True)
class _Scorer:
    """The estimator of a spec, and for ``observation = "rod"`` the rod model that re-solves
    its hypotheses with ΔM's noise std (N,)."""

    estimator: ContactEstimator
    rod: RodModel | None
    dM_std: FloatArray

    def estimate(self, q: FloatArray, tensions: FloatArray) -> ContactEstimate:
        e = self.estimator.update(q, tensions)
        if self.rod is None:
            return e
        from cathsense.estimation.rod_solve import refine_estimate

        return refine_estimate(self.rod, e, q, tensions, self.dM_std)


_SCORERS: dict[tuple[Any, ...], _Scorer] = {}


def _scorer(spec: SweepSpec) -> _Scorer:
    """One scorer per worker process and spec (reset per case; it holds no case state)."""
    key = (
        spec.robot,
        spec.estimator_noise_N,
        spec.estimator_false_alarm,
        spec.estimator_baseline,
        spec.estimator_observation,
    )
    sc = _SCORERS.get(key)
    if sc is None:
        obs: ObservationModel | None = None
        if spec.estimator_observation == "cosserat":
            from cathsense.sim.linearise import CosseratObservationModel

            obs = CosseratObservationModel(spec.robot)
        # one static sample per case, so no debounce
        cfg = EstimatorConfig(
            tension_noise_N=spec.estimator_noise_N,
            false_alarm=spec.estimator_false_alarm,
            debounce=1,
        )
        # "rod": the default estimator, converged on the rod model of the NOMINAL robot
        # (cables held, as the robot holds them), so model errors still apply
        rod_obs = spec.estimator_observation == "rod"
        est = ContactEstimator(
            spec.robot, cfg, observation=obs, baseline=spec.estimator_baseline,
            model="rod" if rod_obs else "linear", converge=True,
        )  # fmt: skip
        sc = _Scorer(est, None, dM_noise_std(spec.robot, spec.estimator_noise_N))
        _SCORERS.clear()
        _SCORERS[key] = sc
    return sc


def _norm(v: FloatArray) -> float:
    return float(np.linalg.norm(v))


def run_case(spec: SweepSpec, k: int) -> dict[str, Any]:
    """Row of case k (see :func:`columns`); floats that do not apply are NaN."""
    robot = spec.robot
    n = robot.n_units
    rng = np.random.default_rng([spec.seed, k])
    # fixed draw order: changing it changes every sweep's results
    noise = spec.tension_noise_N.sample(rng)
    dE = spec.youngs_modulus_rel.sample(rng, n)
    dr = spec.hole_radius_rel.sample(rng, n)
    dL = spec.length_rel.sample(rng, n)
    mu = spec.friction_mu.sample(rng)
    unit = int(spec.contact_unit.sample(rng)) - 1
    sigma = spec.contact_sigma.sample(rng)
    torque_Nmm = spec.contact_torque_Nmm.sample(rng)
    angle = math.radians(spec.contact_angle_deg.sample(rng))
    alpha = spec.alpha_deg.sample(rng, n)
    beta = spec.beta_deg.sample(rng, n)
    e_T = rng.standard_normal((n, 3))
    e_tare = rng.standard_normal((n, 3))

    row: dict[str, Any] = dict.fromkeys(columns(n), math.nan)
    row.update(case=k, status="ok", message="", noise_N=noise, mu=mu)
    row.update(mu_applied=FRICTION_APPLIED, kind=spec.contact_kind, unit_true=unit + 1)
    row.update(hold=spec.reference_hold, observation=spec.estimator_observation)
    row.update(sigma_true=sigma, torque_true_Nmm=torque_Nmm, angle_deg=math.degrees(angle))
    for i in range(n):
        row[f"dE_rel_{i + 1}"] = float(dE[i])
        row[f"dr_rel_{i + 1}"] = float(dr[i])
        row[f"dL_rel_{i + 1}"] = float(dL[i])
        row[f"alpha_deg_{i + 1}"] = float(alpha[i])
        row[f"beta_deg_{i + 1}"] = float(beta[i])
    row.update(unit_est=0, unit_ok=False, observable=False)

    true_robot = perturbed_robot(robot, dE, dr, dL)
    q = np.stack([np.radians(alpha), np.radians(beta)], axis=1)
    frames = forward(true_robot, q)
    tau = torque_Nmm * 1e-3
    force, moment = np.zeros(3), np.zeros(3)
    if spec.contact_kind == "force":
        # force normal to the (constant-curvature) backbone, scaled so its torque about
        # o_(c−1) has the sampled magnitude
        P = arc_points(true_robot, q, unit, np.array([sigma]), frames)[0]
        d = math.cos(angle) * P[:3, 0] + math.sin(angle) * P[:3, 1]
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
            true_robot,
            q,
            unit,
            sigma,
            force,
            moment,
            spec.estimator_baseline == "tare",
            spec.reference_hold,
        )
    except (SimulationError, HoldError, np.linalg.LinAlgError) as exc:
        # a singular secant Jacobian is a cable hold that failed too
        row.update(status="sim_failed", message=str(exc).replace("\n", " "))
        return row
    # cables only pull: a reading cannot go below zero
    T_meas = np.maximum(truth.tensions_N + noise * e_T, 0.0)
    sc = _scorer(spec)
    est = sc.estimator
    est.reset()
    if spec.estimator_baseline == "tare":
        assert truth.tare_tensions_N is not None
        est.tare(np.maximum(truth.tare_tensions_N + noise * e_tare, 0.0))
    e = sc.estimate(q, T_meas)
    row.update(unit_est=e.contact_unit, unit_ok=e.contact_unit == unit + 1)
    row.update(observable=bool(e.observable), chi2_max=float(np.max(e.chi2)))
    if spec.contact_kind == "moment":
        best: FloatArray | None = e.torque_base  # the article's hypothesis is the truth here
    else:
        best = e.torque_origin_base
    row["torque_est_Nmm"] = 1e3 * _norm(best if best is not None else e.torque_base)
    if e.contact_unit != unit + 1:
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
    return row


def run_cases(spec: SweepSpec, first: int, stop: int) -> list[dict[str, Any]]:
    """Rows of cases first … stop−1."""
    return [run_case(spec, k) for k in range(first, stop)]
