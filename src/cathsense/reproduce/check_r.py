"""Check R: random out-of-plane contacts on the three-unit robot (not in the article).

C and D sweep the article's planar configurations. R draws configurations and loads
at random (seeded), out of every plane, to show that the rod-model estimate holds
away from the cases it is reported on: q_i with α_i uniform in [0, 360°) and β_i
in [5°, 60°], a contacted unit, and either a pure moment ⊥ z_(c−1) in a random
direction or a point force normal to the backbone at random σ ∈ [0.2, 1] and angle,
10–60 N·mm. The cables are held (:mod:`cathsense.reproduce.holds`). Scored on the rod
model: the pure-moment cases' error, and for point forces on units ≥ 2 the torque
about o_(c−1), the point and the force magnitude.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cathsense.kinematics import forward
from cathsense.reproduce._common import (
    MODELS,
    NMM,
    Bench,
    Progress,
    eq19,
    noop,
    normal_force_dir,
    pct,
)
from cathsense.reproduce.holds import HoldError
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.sim.results import ConvergenceError, ImpossibleRequestError

R_CASES = 40
R_TARGET_PCT = 2.0  # the D-moment target, applied to every random case


def _draw(rng: np.random.Generator, n_units: int) -> tuple[np.ndarray, int, str, float, float]:
    q = np.empty((n_units, 2))
    q[:, 0] = rng.uniform(0.0, 2.0 * math.pi, n_units)
    q[:, 1] = np.radians(rng.uniform(5.0, 60.0, n_units))
    c = int(rng.integers(0, n_units))
    kind = "moment" if rng.random() < 0.5 else "force"
    return q, c, kind, float(rng.uniform(10.0, 60.0)), float(rng.uniform(0.0, 2.0 * math.pi))


def check_R(
    robot: Robot, options: SimOptions, progress: Progress = noop, seed: int = 11
) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    sim = Simulator(robot, options)
    cases: list[dict[str, Any]] = []
    for _ in range(R_CASES):
        q, c, kind, mag, angle = _draw(rng, robot.n_units)
        sigma = float(rng.uniform(0.2, 1.0))
        case: dict[str, Any] = {
            "q_deg": np.degrees(q).tolist(),
            "unit": c + 1,
            "kind": kind,
            "magnitude_Nmm": mag,
        }
        try:
            _case(robot, sim, q, c, kind, mag, angle, sigma, case)
        except (ConvergenceError, ImpossibleRequestError, HoldError) as exc:
            # the reference has no equilibrium here (a slack cable, or none it can find):
            # kept and counted, never dropped silently
            case["reference_failed"] = str(exc)
        cases.append(case)
        progress(1)
    return _summary(cases, seed)


def _case(
    robot: Robot,
    sim: Simulator,
    q: np.ndarray,
    c: int,
    kind: str,
    mag: float,
    angle: float,
    sigma: float,
    case: dict[str, Any],
) -> None:
    bench = Bench(robot, sim, q)
    if kind == "moment":
        R = forward(robot, q)[c, :3, :3]
        N = mag * NMM * (R[:, :2] @ np.array([math.cos(angle), math.sin(angle)]))
        _, dM, ests = bench.estimates(PointLoad(c, 1.0, moment=N))
        case["applied_Nmm"] = (N / NMM).tolist()
        case["eq19_error_pct"] = pct(float(np.linalg.norm(eq19(robot, q, dM, c) - N)), mag * NMM)
        for m in MODELS:
            e = ests[m]
            case[f"{m}_unit"] = e.contact_unit
            case[f"{m}_error_pct"] = pct(float(np.linalg.norm(e.torque_base - N)), mag * NMM)
    else:
        d, p = normal_force_dir(robot, q, c, sigma, angle)
        lever = float(np.linalg.norm(np.cross(p - forward(robot, q)[c, :3, 3], d)))
        F = mag * NMM / lever * d
        res, dM, ests = bench.estimates(PointLoad(c, sigma, force=F))
        truth = res.loads[0].torque_about_unit_base_Nm[c]
        tn = float(np.linalg.norm(truth))
        case.update(sigma=sigma, force_N=F.tolist(), truth_torque_origin_Nmm=(truth / NMM).tolist())
        for m in MODELS:
            e = ests[m]
            case[f"{m}_unit"] = e.contact_unit
            case[f"{m}_observable"] = bool(e.observable)
            if e.observable and e.torque_origin_base is not None and e.force_base is not None:
                case[f"{m}_torque_error_pct"] = pct(
                    float(np.linalg.norm(e.torque_origin_base - truth)), tn
                )
                case[f"{m}_point_error_pct"] = 100.0 * abs(float(e.contact_s or 0.0) - sigma)
                case[f"{m}_force_error_pct"] = pct(
                    abs(float(np.linalg.norm(e.force_base)) - float(np.linalg.norm(F))),
                    float(np.linalg.norm(F)),
                )


def _summary(cases: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    def worst(key: str, m: str = "rod") -> float | None:
        vals = [x[f"{m}_{key}"] for x in cases if f"{m}_{key}" in x]
        return max(vals) if vals else None

    by_model = {
        m: {
            "moment_error_pct": worst("error_pct", m),
            "torque_error_pct": worst("torque_error_pct", m),
            "point_error_pct_of_length": worst("point_error_pct", m),
            "force_error_pct": worst("force_error_pct", m),
            "identified_pct": 100.0
            * float(np.mean([x[f"{m}_unit"] == x["unit"] for x in cases if f"{m}_unit" in x])),
        }
        for m in MODELS
    }
    rod = by_model["rod"]
    head = [v for v in (rod["moment_error_pct"], rod["torque_error_pct"]) if v is not None]
    return {
        "max_error_pct": max(head) if head else None,
        "model": "rod",
        "hold": "cables",
        "seed": seed,
        "by_model": by_model,
        "identified_pct": rod["identified_pct"],
        "reference_failed": sum("reference_failed" in x for x in cases),
        "cases": cases,
    }
