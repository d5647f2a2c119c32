"""The article's checks A–E (PHYSICS.md §6) against the Cosserat reference simulator.

Every check compares the fast model or the estimator with an independent
reference solve; nothing here is fitted to the cases. Each function returns a
JSON-ready dict: ``max_error_pct``, ``cases`` (inputs, truth, estimate) and any
extra summaries.

C and D hold each unit's cable lengths, as a position-controlled robot does
(PHYSICS.md §4; :mod:`cathsense.reproduce.holds`). Their estimators:

- ``eq19``: the article's bare −ΔM_c (eq. 19), mapped to frame {0};
- ``cc-mean``: the linear constant-curvature mean-form solve (no torsion);
- ``rod`` (scored): the same hypotheses on the estimator's nonlinear rod model with
  torsion (:mod:`cathsense.estimation.rod_model`), written from PHYSICS.md and
  sharing no code with the reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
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
from cathsense.kinematics import arc_points, forward, joints_from_motor_angles, motor_angles
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, SimResult, Simulator
from cathsense.statics import QuasiStaticModel, driving_moments, motor_torques_from_tensions
from cathsense.util.types import FloatArray

Progress = Callable[[int], None]
NMM = 1e-3  # N·m per N·mm

MODELS = ("rod", "cc-mean")
HEADLINE = "rod"  # the scored model; cc-mean and eq. 19 are reported beside it


def _pct(err: float, ref: float) -> float:
    return 100.0 * err / ref


def _noop(_: int) -> None:
    return None


# --- A and B: free-space driving forces --------------------------------------------------


def _free_space_case(sim: Simulator, model: QuasiStaticModel, q: FloatArray) -> dict[str, Any]:
    ref = sim.solve_joints(q).tensions_N[0]
    fast = model.tensions(q)[0]
    err = np.abs(fast - ref) / ref * 100.0
    return {
        "alpha_deg": math.degrees(q[0, 0]),
        "beta_deg": math.degrees(q[0, 1]),
        "reference_N": ref.tolist(),
        "model_N": fast.tolist(),
        "error_pct": err.tolist(),
    }


def _disk_options(options: SimOptions) -> SimOptions:
    """The article's FEM had real guide disks: A and B use discrete-disk tendon paths."""
    return replace(options, tendon_path="disks")


def check_A(robot: Robot, options: SimOptions, progress: Progress = _noop) -> dict[str, Any]:
    """α = 0, β 0…90°: driving force, fast model vs reference (joints hold, disk paths)."""
    sim, model = Simulator(robot, _disk_options(options)), QuasiStaticModel(robot)
    cases = []
    for beta in np.linspace(0.0, 90.0, 19):
        c = _free_space_case(sim, model, np.array([[0.0, math.radians(beta)]]))
        # the driving force is the pulling cable's (cable 1 at φ = 0 for α = 0)
        c["driving_error_pct"] = c["error_pct"][0]
        cases.append(c)
        progress(1)
    return {
        "max_error_pct": max(c["driving_error_pct"] for c in cases),
        "tendon_path": "disks",
        "cases": cases,
    }


def check_B(robot: Robot, options: SimOptions, progress: Progress = _noop) -> dict[str, Any]:
    """β = 30°, α 0…360°: every cable's force, fast model vs reference (disk paths)."""
    sim, model = Simulator(robot, _disk_options(options)), QuasiStaticModel(robot)
    cases = []
    for alpha in np.arange(0.0, 360.0, 15.0):
        cases.append(
            _free_space_case(sim, model, np.array([[math.radians(alpha), math.radians(30.0)]]))
        )
        progress(1)
    return {
        "max_error_pct": max(max(c["error_pct"]) for c in cases),
        "tendon_path": "disks",
        "cases": cases,
    }


# --- shared estimation helpers -----------------------------------------------------------

# The estimator's tension noise model in C and D (1 mN): the reference's data are
# noise-free, and this sets only the significance test and the solves' weights.
CD_TENSION_NOISE_N = 1e-3
ROD_ELEMENTS = 8


def _eq19(robot: Robot, q: FloatArray, dM: FloatArray, c: int) -> FloatArray:
    R = forward(robot, q)[c, :3, :3]
    return R[:, :2] @ (-dM[c])


def _moment_dirs(robot: Robot, q: FloatArray, c: int) -> dict[str, FloatArray]:
    """Unit moment directions ⊥ z_(c−1): about the bending axis, in the bending plane, between."""
    R = forward(robot, q)[c, :3, :3]
    a = q[c, 0]
    axis = R @ np.array([-math.sin(a), math.cos(a), 0.0])
    plane = R @ np.array([math.cos(a), math.sin(a), 0.0])
    between = (axis + plane) / math.sqrt(2.0)
    return {"bending-axis": axis, "bending-plane": plane, "between": between}


def _normal_force_dir(
    robot: Robot, q: FloatArray, c: int, sigma: float, angle: float
) -> tuple[FloatArray, FloatArray]:
    """Unit force direction ⟂ backbone at σ (angle in the cross-section), and the point (3,)."""
    pose = arc_points(robot, q, c, [sigma])[0]
    d = pose[:3, :2] @ np.array([math.cos(angle), math.sin(angle)])
    return d, pose[:3, 3].copy()


class _Bench:
    """One configuration q held by its cables on the reference, and the estimators on it.

    ``estimates(load)`` solves the reference with the load, and returns the change of the
    driving moments and the estimates (tare baseline): ``cc-mean`` (the linear
    constant-curvature solve) and ``rod`` (the default estimator: the same hypotheses on
    the nonlinear rod model, converged, as ``cathsense estimate`` runs it).
    With ``hold="end-disk"`` the reference's own ``joints`` hold is used instead, and the
    rod model is told so.
    """

    def __init__(self, robot: Robot, sim: Simulator, q: FloatArray, hold: str = "cables") -> None:
        self.robot, self.sim, self.q, self.hold = robot, sim, q, hold
        self.free = self._solve(())
        self.rod = RodModel(robot, ROD_ELEMENTS, hold=hold)
        self.std = dM_noise_std(robot, CD_TENSION_NOISE_N)

    def _solve(self, loads: tuple[PointLoad, ...]) -> SimResult:
        if self.hold == "cables":
            return solve_cables_held(self.sim, self.q, loads)
        return self.sim.solve_joints(self.q, loads=loads)

    def estimates(self, load: PointLoad) -> tuple[SimResult, FloatArray, dict[str, Any]]:
        res = self._solve((load,))
        dM = driving_moments(self.robot, res.tensions_N) - driving_moments(
            self.robot, self.free.tensions_N
        )
        cfg = EstimatorConfig(debounce=1, tension_noise_N=CD_TENSION_NOISE_N)
        out: dict[str, Any] = {}
        for name in ("cc-mean", "rod"):
            est = ContactEstimator(
                self.robot,
                cfg,
                baseline="tare",
                model="linear" if name == "cc-mean" else "rod",
                converge=True,
                rod_model=self.rod,
            )
            est.tare(self.free.tensions_N)
            out[name] = est.update(self.q, res.tensions_N)
        return res, dM, out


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
        bench = _Bench(robot, sim, q)
        other = _Bench(robot, sim, q, hold="end-disk") if end_disk else None
        for dname, d in _moment_dirs(robot, q, c).items():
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
                est19 = _eq19(robot, q, dM, c)
                case["eq19_Nmm"] = (est19 / NMM).tolist()
                case["eq19_error_pct"] = _pct(float(np.linalg.norm(est19 - N)), mag * NMM)
                if other is not None:
                    _, _, o = other.estimates(load)
                    ests["rod-end-disk"] = o["rod"]
                for m, e in ests.items():
                    case[f"{m}_unit"] = e.contact_unit
                    case[f"{m}_Nmm"] = (e.torque_base / NMM).tolist()
                    case[f"{m}_error_pct"] = _pct(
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
        bench = _Bench(robot, sim, q)
        o_c = forward(robot, q)[c, :3, 3]
        for n_s, sigma in enumerate(sigmas):
            d, p = _normal_force_dir(robot, q, c, sigma, angle=0.7 * n_s)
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
                est19 = _eq19(robot, q, dM, c)
                case["eq19_error_pct"] = _pct(float(np.linalg.norm(est19 - truth)), tn)
                for m, e in ests.items():
                    case[f"{m}_unit"] = e.contact_unit
                    case[f"{m}_article_Nmm"] = (e.torque_base / NMM).tolist()
                    case[f"{m}_article_error_pct"] = _pct(
                        float(np.linalg.norm(e.torque_base - truth)), tn
                    )
                    case[f"{m}_observable"] = bool(e.observable)
                    if e.observable:
                        assert e.torque_origin_base is not None and e.force_base is not None
                        case[f"{m}_torque_origin_Nmm"] = (e.torque_origin_base / NMM).tolist()
                        case[f"{m}_torque_error_pct"] = _pct(
                            float(np.linalg.norm(e.torque_origin_base - truth)), tn
                        )
                        case[f"{m}_force_N"] = e.force_base.tolist()
                        case[f"{m}_force_error_pct"] = _pct(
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


def check_C_moment(robot: Robot, options: SimOptions, progress: Progress = _noop) -> dict[str, Any]:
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


def check_C_force(robot: Robot, options: SimOptions, progress: Progress = _noop) -> dict[str, Any]:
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


def check_D_moment(robot: Robot, options: SimOptions, progress: Progress = _noop) -> dict[str, Any]:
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


def check_D_force(robot: Robot, options: SimOptions, progress: Progress = _noop) -> dict[str, Any]:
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


# --- E: the bench experiment in simulation -----------------------------------------------

E_PHASES = [((0.0, 30.0), 1.0), ((0.0, 30.0), 0.6), ((60.0, 50.0), 1.0)]
E_READS = 16
E_PRETENSION_N = 5.0  # the bench's minimum cable tension: no cable may go slack at 60 N·mm
E_RAMP_NMM = np.linspace(0.0, 60.0, 13)


def check_E(
    robot: Robot, options: SimOptions, progress: Progress = _noop, seed: int = 5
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
        d, p = _normal_force_dir(robot, q0, c, sigma, angle=0.0)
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
                row["known_point_error_pct"] = _pct(float(np.linalg.norm(known_rod - truth)), tn)
                row["cc-mean_known_point_error_pct"] = _pct(
                    float(np.linalg.norm(cc_known - truth)), tn
                )
                row["article_error_pct"] = _pct(float(np.linalg.norm(e.torque_base - truth)), tn)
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


def finding_mean_form(robot: Robot, options: SimOptions) -> dict[str, Any]:
    """PHYSICS.md §4's finding, measured on the reference rod with the cables held.

    A straight unit held at its joint variables, a perpendicular force at fraction σ:
    the change of the cable moment over the base-origin torque is σ/2 (mean form),
    where the article's eq. 19 assumes 1. Also a pure moment ⊥ z in the bending
    plane at β = 30°: the fraction the cables read with the cables held, and with
    the end disk held instead (the reference's ``joints`` hold).
    """
    sim = Simulator(robot, options)
    q0 = np.array([[0.0, 1e-9]])
    free = solve_cables_held(sim, q0)
    rows = []
    for sigma in (0.25, 0.5, 0.75, 1.0):
        F = np.array([0.1, 0.0, 0.0])
        res = solve_cables_held(sim, q0, (PointLoad(0, sigma, force=F),))
        dM = driving_moments(robot, res.tensions_N) - driving_moments(robot, free.tensions_N)
        base = float(np.linalg.norm(res.loads[0].torque_about_unit_base_Nm[0]))
        rows.append(
            {"sigma": sigma, "ratio": float(np.linalg.norm(dM[0])) / base, "mean_form": sigma / 2}
        )
    q30 = np.radians(np.array([[0.0, 30.0]]))
    N = 0.005 * np.array([1.0, 0.0, 0.0])  # ⊥ z_0, in the bending plane of α = 0
    read = {}
    for hold in ("cables", "end-disk"):
        solve = (
            (lambda loads: solve_cables_held(sim, q30, loads))
            if hold == "cables"
            else (lambda loads: sim.solve_joints(q30, loads=loads))
        )
        dM = driving_moments(robot, solve((PointLoad(0, 1.0, moment=N),)).tensions_N)
        dM = dM - driving_moments(robot, solve(()).tensions_N)
        read[hold] = float(np.linalg.norm(_eq19(robot, q30, dM, 0))) / float(np.linalg.norm(N))
    cc = ConstantCurvatureObservation(robot).sensitivity(q30, 0, 1.0).apply(np.zeros(3), N)
    cc_read = float(np.linalg.norm(cc[0])) / float(np.linalg.norm(N))
    return {
        "point_force_ratio": rows,
        "in_plane_moment_read": read["cables"],
        "in_plane_moment_read_end_disk_held": read["end-disk"],
        "in_plane_moment_cc_mean": cc_read,
    }
