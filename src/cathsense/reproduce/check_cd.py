"""Checks C and D (PHYSICS.md §6): contact torque, force and point on one and three units.

C and D hold each unit's cable lengths, as a position-controlled robot does
(PHYSICS.md §4; :mod:`cathsense.reproduce.holds`). Their estimators:

- ``eq19``: the article's bare −ΔM_c (eq. 19), mapped to frame {0};
- ``cc-mean``: the linear constant-curvature mean-form solve (no torsion);
- ``rod`` (scored): the same hypotheses on the estimator's nonlinear rod model with
  torsion (:mod:`cathsense.estimation.rod_model`), written from PHYSICS.md and
  sharing no code with the reference.

C: one unit, pure end-disk moments and point forces; D: three units in one plane, each
unit swept in turn, also scoring which unit is identified and that distal units read
nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cathsense.kinematics import forward
from cathsense.reproduce._common import (
    HEADLINE,
    MODELS,
    NMM,
    Bench,
    Progress,
    eq19,
    moment_dirs,
    noop,
    normal_force_dir,
    pct,
)
from cathsense.reproduce.finding import finding_mean_form
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.util.types import FloatArray


def _moment_cases(
    robot: Robot,
    options: SimOptions,
    configs: list[FloatArray],
    unit_of: Callable[[int], int],
    magnitudes_Nmm: list[float],
    directions: tuple[str, ...],
    progress: Progress,
    end_disk: bool = False,
) -> list[dict[str, Any]]:
    """Pure moments at unit c's end disk, scored as the article's contact torque.

    end_disk: also rerun every case on the reference's ``joints`` hold (end disks held)
    with the rod model told so (``rod-end-disk``): the model is right for either hold.
    """
    sim = Simulator(robot, options)
    cases = []
    for k, q in enumerate(configs):
        c = unit_of(k)
        bench = Bench(robot, sim, q)
        other = Bench(robot, sim, q, hold="end-disk") if end_disk else None
        for dname, d in moment_dirs(robot, q, c).items():
            if dname not in directions:
                continue
            for mag in magnitudes_Nmm:
                N = mag * NMM * d
                load = PointLoad(c, 1.0, moment=N)
                res, dM, ests = bench.estimates(load)
                case: dict[str, Any] = {
                    "q_deg": np.degrees(q).tolist(),
                    "unit": c + 1,
                    "direction": dname,
                    "applied_Nmm": (N / NMM).tolist(),
                    "dM_Nmm": (dM / NMM).tolist(),
                    "tensions_free_N": bench.free.tensions_N.tolist(),
                    "tensions_N": res.tensions_N.tolist(),
                }
                est19 = eq19(robot, q, dM, c)
                case["eq19_Nmm"] = (est19 / NMM).tolist()
                case["eq19_error_pct"] = pct(float(np.linalg.norm(est19 - N)), mag * NMM)
                if other is not None:
                    _, _, o = other.estimates(load)
                    ests["rod-end-disk"] = o["rod"]
                for m, e in ests.items():
                    case[f"{m}_unit"] = e.contact_unit
                    case[f"{m}_Nmm"] = (e.torque_base / NMM).tolist()
                    case[f"{m}_error_pct"] = pct(
                        float(np.linalg.norm(e.torque_base - N)), mag * NMM
                    )
                case["distal_unchanged"] = _distal_unchanged(dM, c)
                cases.append(case)
                progress(1)
    return cases


def _force_cases(
    robot: Robot,
    options: SimOptions,
    configs: list[FloatArray],
    unit_of: Callable[[int], int],
    torques_Nmm: list[float],
    sigmas: tuple[float, ...],
    progress: Progress,
) -> list[dict[str, Any]]:
    """Point forces normal to the backbone at σ, at angles 0, 0.7, 1.4 rad in the section."""
    sim = Simulator(robot, options)
    cases = []
    for k, q in enumerate(configs):
        c = unit_of(k)
        bench = Bench(robot, sim, q)
        o_c = forward(robot, q)[c, :3, 3]
        for n_s, sigma in enumerate(sigmas):
            d, p = normal_force_dir(robot, q, c, sigma, angle=0.7 * n_s)
            lever = float(np.linalg.norm(np.cross(p - o_c, d)))
            for tau in torques_Nmm:
                F = tau * NMM / lever * d
                res, dM, ests = bench.estimates(PointLoad(c, sigma, force=F))
                truth = res.loads[0].torque_about_unit_base_Nm[c]
                tn = float(np.linalg.norm(truth))
                case: dict[str, Any] = {
                    "q_deg": np.degrees(q).tolist(),
                    "unit": c + 1,
                    "sigma": sigma,
                    "force_angle_rad": 0.7 * n_s,
                    "force_N": F.tolist(),
                    "truth_torque_origin_Nmm": (truth / NMM).tolist(),
                    "dM_Nmm": (dM / NMM).tolist(),
                    "tensions_free_N": bench.free.tensions_N.tolist(),
                    "tensions_N": res.tensions_N.tolist(),
                }
                est19 = eq19(robot, q, dM, c)
                case["eq19_error_pct"] = pct(float(np.linalg.norm(est19 - truth)), tn)
                for m, e in ests.items():
                    case[f"{m}_unit"] = e.contact_unit
                    case[f"{m}_article_Nmm"] = (e.torque_base / NMM).tolist()
                    case[f"{m}_article_error_pct"] = pct(
                        float(np.linalg.norm(e.torque_base - truth)), tn
                    )
                    case[f"{m}_observable"] = bool(e.observable)
                    if e.observable:
                        assert e.torque_origin_base is not None and e.force_base is not None
                        case[f"{m}_torque_origin_Nmm"] = (e.torque_origin_base / NMM).tolist()
                        case[f"{m}_torque_error_pct"] = pct(
                            float(np.linalg.norm(e.torque_origin_base - truth)), tn
                        )
                        case[f"{m}_force_N"] = e.force_base.tolist()
                        case[f"{m}_force_error_pct"] = pct(
                            abs(float(np.linalg.norm(e.force_base)) - float(np.linalg.norm(F))),
                            float(np.linalg.norm(F)),
                        )
                        case[f"{m}_point_error_pct"] = 100.0 * abs(
                            float(e.contact_s or 0.0) - sigma
                        )
                case["distal_unchanged"] = _distal_unchanged(dM, c)
                cases.append(case)
                progress(1)
    return cases


def _distal_unchanged(dM: FloatArray, c: int) -> bool:
    """Units > c unchanged: below 0.1 % of the contact's own change (solver tolerance)."""
    own = float(np.abs(dM[: c + 1]).max())
    return bool(np.abs(dM[c + 1 :]).max(initial=0.0) <= 1e-3 * own)


def _max(cases: list[dict[str, Any]], key: str) -> float | None:
    vals = [c[key] for c in cases if key in c]
    return max(vals) if vals else None


def _by_direction(cases: list[dict[str, Any]], key: str) -> dict[str, float | None]:
    """Max of ``key`` split by load direction (moments) or in/out of the bending plane (forces)."""
    if cases and "direction" in cases[0]:
        names = sorted({c["direction"] for c in cases})
        return {n: _max([c for c in cases if c["direction"] == n], key) for n in names}
    planar = [c for c in cases if c.get("force_angle_rad", 0.0) == 0.0]
    other = [c for c in cases if c.get("force_angle_rad", 0.0) != 0.0]
    return {"in-plane force": _max(planar, key), "out-of-plane force": _max(other, key)}


def _summary(cases: list[dict[str, Any]], keys: list[str]) -> dict[str, float | None]:
    return {k: _max(cases, k) for k in keys}


# --- C: one unit -------------------------------------------------------------------------

C_CONFIGS_DEG = [(0.0, 30.0), (45.0, 45.0), (120.0, 60.0), (-60.0, 20.0), (200.0, 80.0)]
C_MAGNITUDES_NMM = [10.0, 20.0, 35.0, 50.0, 60.0]


def _c_configs() -> list[FloatArray]:
    return [np.radians(np.array([cfg])) for cfg in C_CONFIGS_DEG]


def check_C_moment(robot: Robot, options: SimOptions, progress: Progress = noop) -> dict[str, Any]:
    cases = _moment_cases(
        robot, options, _c_configs(), lambda k: 0, C_MAGNITUDES_NMM,
        ("bending-axis", "bending-plane", "between"), progress, end_disk=True,
    )  # fmt: skip
    keys = ["rod_error_pct", "cc-mean_error_pct", "eq19_error_pct", "rod-end-disk_error_pct"]
    return {
        "max_error_pct": _max(cases, f"{HEADLINE}_error_pct"),
        "model": HEADLINE,
        "hold": "cables",
        "by_model": _summary(cases, keys),
        "by_direction": _by_direction(cases, f"{HEADLINE}_error_pct"),
        "cases": cases,
    }


def check_C_force(robot: Robot, options: SimOptions, progress: Progress = noop) -> dict[str, Any]:
    cases = _force_cases(
        robot, options, _c_configs(), lambda k: 0, C_MAGNITUDES_NMM, (0.33, 0.67, 1.0), progress
    )
    keys = ["rod_article_error_pct", "cc-mean_article_error_pct", "eq19_error_pct"]
    return {
        "max_error_pct": _max(cases, f"{HEADLINE}_article_error_pct"),
        "model": HEADLINE,
        "hold": "cables",
        "by_model": _summary(cases, keys),
        "observable": False,
        "finding": finding_mean_form(robot, options),
        "note": "one unit cannot observe the torque about o_0: the error is the article's "
        "contact torque against the true torque about o_0",
        "cases": cases,
    }


# --- D: three units ----------------------------------------------------------------------

D_BETAS_DEG = [0.0, 15.0, 30.0, 45.0, 60.0]
D_MAGNITUDES_NMM = [10.0, 35.0, 60.0]


def _d_configs() -> tuple[list[FloatArray], list[int]]:
    """Phases D1–D3: unit c (3, 2, 1) swept 0→60°, the others at 30°, all in one plane (α = 0)."""
    configs, units = [], []
    for c in (2, 1, 0):
        for beta in D_BETAS_DEG:
            q = np.zeros((3, 2))
            q[:, 1] = math.radians(30.0)
            q[c, 1] = math.radians(beta)
            configs.append(q)
            units.append(c)
    return configs, units


def _per_unit(cases: list[dict[str, Any]], key: str) -> dict[str, float | None]:
    return {str(u): _max([c for c in cases if c["unit"] == u], key) for u in (1, 2, 3)}


def _identified(cases: list[dict[str, Any]], model: str) -> float:
    return 100.0 * float(np.mean([c[f"{model}_unit"] == c["unit"] for c in cases]))


def check_D_moment(robot: Robot, options: SimOptions, progress: Progress = noop) -> dict[str, Any]:
    configs, units = _d_configs()
    cases = _moment_cases(
        robot, options, configs, lambda k: units[k], D_MAGNITUDES_NMM,
        ("bending-axis", "between"), progress,
    )  # fmt: skip
    return {
        "max_error_pct": _per_unit(cases, f"{HEADLINE}_error_pct"),
        "model": HEADLINE,
        "hold": "cables",
        "by_model": {m: _per_unit(cases, f"{m}_error_pct") for m in (*MODELS, "eq19")},
        "by_direction": _by_direction(cases, f"{HEADLINE}_error_pct"),
        "identified_pct": _identified(cases, HEADLINE),
        "distal_unchanged": all(c["distal_unchanged"] for c in cases),
        "cases": cases,
    }


def check_D_force(robot: Robot, options: SimOptions, progress: Progress = noop) -> dict[str, Any]:
    configs, units = _d_configs()
    cases = _force_cases(
        robot, options, configs, lambda k: units[k], D_MAGNITUDES_NMM, (0.4, 0.8), progress
    )
    obs = [c for c in cases if c["unit"] >= 2]
    h = HEADLINE
    return {
        "max_error_pct": _per_unit(cases, f"{h}_torque_error_pct")
        | {"1": _max([c for c in cases if c["unit"] == 1], f"{h}_article_error_pct")},
        "model": h,
        "hold": "cables",
        "torque_error_pct": _max(obs, f"{h}_torque_error_pct"),
        "by_direction": {
            "torque": _by_direction(obs, f"{h}_torque_error_pct"),
            "point": _by_direction(obs, f"{h}_point_error_pct"),
            "force": _by_direction(obs, f"{h}_force_error_pct"),
        },
        "point_error_pct_of_length": _max(obs, f"{h}_point_error_pct"),
        "force_error_pct": _max(obs, f"{h}_force_error_pct"),
        "by_model": {
            m: {
                "torque_error_pct": _max(obs, f"{m}_torque_error_pct"),
                "point_error_pct_of_length": _max(obs, f"{m}_point_error_pct"),
                "force_error_pct": _max(obs, f"{m}_force_error_pct"),
                "unit1_article_error_pct": _max(
                    [c for c in cases if c["unit"] == 1], f"{m}_article_error_pct"
                ),
            }
            for m in MODELS
        },
        "identified_pct": _identified(cases, h),
        "distal_unchanged": all(c["distal_unchanged"] for c in cases),
        "observable_pct": 100.0 * float(np.mean([c.get(f"{h}_observable", False) for c in obs])),
        "cases": cases,
    }
