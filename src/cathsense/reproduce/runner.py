"""Run the checks (in parallel processes), score them against the targets, write results.json."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from cathsense.reproduce import check_h, check_r, checks
from cathsense.robot import Robot, load_robot
from cathsense.sim import SimOptions

# check key -> (function, default robot, article's figure, our target, number of cases)
CHECKS: dict[str, tuple[Callable[..., dict[str, Any]], str, Any, Any, int]] = {
    "A": (checks.check_A, "article-1unit", 2.0, 1.0, 19),
    "B": (checks.check_B, "article-1unit", 1.26, 0.6, 24),
    "C-moment": (checks.check_C_moment, "article-1unit", 4.27, 1.0, 75),
    "C-force": (checks.check_C_force, "article-1unit", 4.27, None, 75),
    "D-moment": (
        checks.check_D_moment,
        "article-3unit",
        {"1": 6.71, "2": 5.32, "3": 4.76},
        2.0,
        90,
    ),
    "D-force": (checks.check_D_force, "article-3unit", None, 3.0, 90),
    "E": (checks.check_E, "article-1unit", 4.81, 3.0, 39),
    "H": (check_h.check_H, "article-1unit", None, check_h.H_TARGET_PCT, 60),
    "R": (check_r.check_R, "article-3unit", None, check_r.R_TARGET_PCT, 40),
}
GROUPS = {
    "A": ["A"],
    "B": ["B"],
    "C": ["C-moment", "C-force"],
    "D": ["D-moment", "D-force"],
    "E": ["E"],
    "H": ["H"],
    "R": ["R"],
}
D_FORCE_POINT_TARGET_PCT = 5.0
D_FORCE_FORCE_TARGET_PCT = 5.0
# figures reported beside the scored ones but never scored: the quantity is not observable
NOT_OBSERVABLE = (
    "not observable: one unit cannot see the torque about o_0 (two equations, three "
    "unknowns); the figure is the article's contact torque against the true torque about "
    "o_0 (the σ/2 effect), reported, not scored"
)


def select(checks: str) -> list[str]:
    """ "A,C" -> the check keys; unknown names raise ValueError naming them."""
    out: list[str] = []
    for name in (c.strip() for c in checks.split(",") if c.strip()):
        if name in GROUPS:
            out += GROUPS[name]
        elif name in CHECKS:
            out.append(name)
        else:
            raise ValueError(f"--checks: unknown check {name!r} (choose from A, B, C, D, E, H, R)")
    return list(dict.fromkeys(out))


def _run_one(key: str, robot_name: str | None) -> tuple[str, dict[str, Any], float]:
    from threadpoolctl import threadpool_limits

    fn, default, *_ = CHECKS[key]
    robot = load_robot(robot_name or default)
    t0 = time.perf_counter()
    # the checks' matrices are small (≤ 120²): BLAS threads only contend, and two workers
    # on two cores each starting a BLAS pool ran the whole set 2.2× slower
    with threadpool_limits(limits=1):
        res = fn(robot, SimOptions())
    res["robot"] = robot.name
    return key, res, time.perf_counter() - t0


def score(key: str, res: dict[str, Any]) -> dict[str, Any]:
    """Attach article_pct, target_pct, scored and passed to a check's result.

    ``scored`` has the shape of ``max_error_pct`` (a bool, or a bool per unit): a figure
    of a quantity that is not observable is reported but not scored, ``not_scored`` says
    why, and ``passed`` counts only scored figures (None when none is).
    """
    _, _, article, target, _ = CHECKS[key]
    res["article_pct"] = article
    res["target_pct"] = target
    err = res["max_error_pct"]
    res["scored"] = {u: True for u in err} if isinstance(err, dict) else True
    if key == "C-force":
        res["scored"] = False
        res["not_scored"] = NOT_OBSERVABLE
        res["passed"] = None
    elif key == "D-moment":
        res["passed"] = bool(
            all(v is not None and v <= target for v in err.values())
            and res["identified_pct"] == 100.0
            and res["distal_unchanged"]
        )
    elif key == "R":
        res["passed"] = bool(err is not None and err <= target and res["identified_pct"] == 100.0)
    elif key == "D-force":
        # a contact on unit 1: its figure is C-force's, the article's torque, not scored
        res["scored"]["1"] = False
        res["not_scored"] = NOT_OBSERVABLE
        res["target_pct"] = {
            "torque_origin": target,
            "point_pct_of_length": D_FORCE_POINT_TARGET_PCT,
            "force": D_FORCE_FORCE_TARGET_PCT,
        }
        res["passed"] = bool(
            res["torque_error_pct"] <= target
            and res["point_error_pct_of_length"] <= D_FORCE_POINT_TARGET_PCT
            and res["force_error_pct"] <= D_FORCE_FORCE_TARGET_PCT
            and res["identified_pct"] == 100.0
            and res["distal_unchanged"]
        )
    else:
        res["passed"] = bool(err <= target)
    return res


def warm_kernels() -> float:
    """Compile (or load from numba's cache) the kernels every check uses, in this process.

    Run before the worker pool forks: the workers inherit the compiled code instead of
    each compiling it again (on a fresh install that is ~25 s of compilation per worker,
    and two workers on two cores would both pay it). Returns the seconds it took.
    """
    from dataclasses import replace

    import numpy as np

    from cathsense.estimation import ContactEstimator, EstimatorConfig
    from cathsense.estimation.rod_model import RodModel
    from cathsense.kinematics import motor_angles
    from cathsense.sim import PointLoad, Simulator

    t0 = time.perf_counter()
    robot = load_robot("article-1unit")
    q = np.radians(np.array([[30.0, 30.0]]))
    res = Simulator(robot, SimOptions()).solve_joints(q)
    Simulator(robot, replace(SimOptions(), tendon_path="disks")).solve_joints(q)
    theta = motor_angles(robot, q, res.tensions_N + 5.0)  # taut under friction
    mu = replace(SimOptions(), friction_mu_static=0.1, friction_mu_kinetic=0.1)
    Simulator(robot, mu).solve_motors(theta)
    # a contact on unit 3 of three: the estimator's moment and point solves, the rod
    robot3 = load_robot("article-3unit")
    q3 = np.radians(np.array([[0.0, 30.0], [90.0, 30.0], [0.0, 30.0]]))
    sim3 = Simulator(robot3, SimOptions())
    free = sim3.solve_joints(q3)
    load = PointLoad(2, 0.6, force=np.array([0.0, 0.5, 0.0]))
    res3 = sim3.solve_joints(q3, loads=(load,))
    est = ContactEstimator(
        robot3, EstimatorConfig(debounce=1, tension_noise_N=1e-3), baseline="tare"
    )
    est.tare(free.tensions_N)
    est.update(q3, res3.tensions_N)
    RodModel(robot3).solve(q3, res3.tensions_N, [load])
    return time.perf_counter() - t0


def run_checks(
    keys: list[str],
    robot: Robot | None,
    jobs: int,
    on_done: Callable[[str, float], None] = lambda k, t: None,
) -> dict[str, Any]:
    """Run ``keys``; with ``robot`` given every check uses it (else each its default)."""
    name = None
    if robot is not None:
        name = robot.source if os.path.isfile(robot.source) else robot.name
    results: dict[str, Any] = {}
    if jobs <= 1:
        for k in keys:
            key, res, dt = _run_one(k, name)
            results[key] = score(key, res)
            on_done(key, dt)
    else:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            warm_kernels()
        # the slowest checks first, so two workers finish together
        order = sorted(keys, key=lambda k: -CHECKS[k][4])
        # fork where there is fork: the workers inherit the kernels compiled above
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else None)
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = [pool.submit(_run_one, k, name) for k in order]
            for fut in futures:
                key, res, dt = fut.result()
                results[key] = score(key, res)
                on_done(key, dt)
    return {k: results[k] for k in keys}


def write_results(results: dict[str, Any], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=1), encoding="utf-8")
    tmp.replace(path)
    return path
