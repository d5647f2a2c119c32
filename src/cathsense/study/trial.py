"""One simulated trial: the operator, the plant, the estimator and the condition's feedback.

The robot starts at the scene's joint variables with the driven unit in contact with a
compliant obstacle, in the runtime's plant and scene (:mod:`cathsense.study.plant`). Each
step of ``dt_ms``: the plant settles at the set-point and gives cable tensions and joint
variables, the estimator turns them into a contact estimate, the condition renders it
through the one rendering policy (:func:`cathsense.render.policy.render_torque`; glove
command with the presence floor, or −k·N on the master with its presence floor,
:func:`master_torque`), the operator senses that and moves the master, the master's
rotation (frame {0}) is mapped onto the driven unit's set-point (:func:`apply_master`),
until the operator presses "end" (or ``trial_timeout_s``). :func:`run_trial` returns the
trial's measured fields; :mod:`cathsense.study.runner` runs the session around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cathsense.devices.master.base import MasterInput
from cathsense.estimation import ContactEstimator, EstimatorConfig
from cathsense.io.recording import estimate_payload
from cathsense.kinematics import arc_points, forward, q_from_uv, uv_from_q
from cathsense.render import (
    ALL_OFF,
    Calibration,
    GloveCommand,
    MotorCalibration,
    RenderSettings,
    RenderState,
    UnitTorque,
    get_profile,
    step,
    torque_feedback,
)
from cathsense.render.policy import render_torque, with_presence_floor
from cathsense.robot import Robot
from cathsense.study.definition import Scene, StudyDefinition
from cathsense.study.operator import Cue, Operator
from cathsense.study.plant import Plant, RuntimePlant, runtime_scene, truth_torque
from cathsense.util.types import FloatArray

# --- rendering --------------------------------------------------------------------------


def render_settings(study: StudyDefinition) -> RenderSettings:
    fb = study.feedback
    cal = Calibration((MotorCalibration(threshold_Nmm=fb.glove_threshold_Nmm),) * 6)
    return RenderSettings(
        profile=get_profile(fb.glove_actuator),
        calibration=cal,
        k_Hz_per_Nmm=fb.glove_k_Hz_per_Nmm,
        saturation_Nmm=fb.glove_saturation_Nmm,
        presence_margin_Nmm=fb.glove_presence_margin_Nmm,
    )


def master_torque(
    study: StudyDefinition, rendered_Nm: FloatArray, in_contact: bool, previous_dir: Any
) -> tuple[FloatArray, Any]:
    """The torque condition's −k·N on the master (N·m, (3,)) for the rendered torque
    N (3,) in {0}, with the presence floor ``master_presence_Nmm`` while in contact;
    returns it and the direction the floor used (pass it back next step)."""
    fb = study.feedback
    n_c = np.zeros(3)
    if in_contact:
        n_c, previous_dir = with_presence_floor(
            rendered_Nm, fb.master_presence_Nmm * 1e-3 / max(fb.torque_gain, 1e-12), previous_dir
        )
    wrench = torque_feedback(n_c, fb.torque_gain, fb.master_max_torque_Nmm * 1e-3)
    return np.asarray(wrench.torque_Nm, dtype=float), previous_dir


def open_glove() -> Any:
    """The simulated operator's glove: the in-process ``sim`` backend (it keeps the
    commanded state). Human trials use the runtime's glove (cathsense.study.human)."""
    from cathsense.devices.glove import open_glove as _open

    return _open("sim")


# --- one trial --------------------------------------------------------------------------


def apply_master(
    robot: Robot, q: FloatArray, unit: int, delta_0: FloatArray, frames: FloatArray
) -> FloatArray:
    """Map a rotation increment delta_0 (3,) rad in frame {0} onto unit ``unit`` (0-based).

    In frame {c−1} the unit's rotation vector is (−v, u, 0) (PHYSICS.md §2), so the
    increment's local (x, y) components change (u, v) by (δ_y, −δ_x); torsion about the
    unit's base axis cannot be produced and is dropped. β is kept within [0, β_max].
    """
    local = frames[unit, :3, :3].T @ delta_0
    uv = uv_from_q(q)
    uv[unit, 0] += local[1]
    uv[unit, 1] -= local[0]
    beta = math.hypot(uv[unit, 0], uv[unit, 1])
    bmax = float(robot.beta_max[unit])
    if beta > bmax:
        uv[unit] *= bmax / beta
    out: FloatArray = q_from_uv(uv)
    return out


def truth_payload(
    robot: Robot,
    q: FloatArray,
    points_m: FloatArray,
    forces_N: FloatArray,
    units: Any,
    torque_Nm: FloatArray,
    tip_m: FloatArray | None = None,
) -> dict[str, Any]:
    """The ``/truth`` message (the plant's ground truth): q (N, 2), contacts (C, 3) points
    and forces in {0} with their 1-based units, per-unit moment (N, 3) about o_(i−1), its
    largest magnitude, and the tip position (3,) (``tip_m``, computed if not given)."""
    mags = np.linalg.norm(torque_Nm, axis=1)
    return {
        "q_rad": q,
        "in_contact": bool(len(units)),
        "contact_units": [int(u) for u in units],
        "contact_points_m": points_m,
        "contact_forces_N": forces_N,
        "torque_Nm": torque_Nm,
        "max_torque_Nm": float(np.max(mags)) if mags.size else 0.0,
        "tip_m": forward(robot, q)[-1, :3, 3] if tip_m is None else tip_m,
    }


def _log_step(
    log: Any,
    robot: Robot,
    t: float,
    out: Any,
    truth_tq: FloatArray,
    est: Any,
    rendered_Nm: FloatArray,
    glove_cmd: GloveCommand | None,
    master_tau: FloatArray | None,
    action: Any,
    first: bool,
) -> None:
    """One step of a simulated trial on the runtime's channels (set-point, tensions,
    estimate, glove or master feedback) plus ``/truth`` and ``/operator/action``."""
    if first:
        log.write("/trial/event", t, {"event": "start"})
    log.setpoint(t, out.motor_rad, out.q_setpoint)
    log.tensions(t, out.tensions)
    log.estimate(t, estimate_payload(est, rendered_Nm if est.contact_unit else None))
    if glove_cmd is not None:
        log.glove_command(t, glove_cmd)
    if master_tau is not None:
        log.master_feedback(t, np.zeros(3), master_tau)
    q = out.q
    frames = forward(robot, q)
    loads = out.truth_loads
    pts = np.array(
        [arc_points(robot, q, ld.unit, [ld.sigma], frames)[0, :3, 3] for ld in loads]
    ).reshape(-1, 3)
    forces = np.array([ld.force for ld in loads]).reshape(-1, 3)
    units = [ld.unit + 1 for ld in loads]
    tip = frames[-1, :3, 3]
    log.write("/truth", t, truth_payload(robot, q, pts, forces, units, truth_tq, tip))
    log.write(
        "/operator/action", t, {"master_delta_rad": action.master_delta_rad, "end": action.end}
    )


@dataclass(frozen=True)
class _Step:
    """One plant answer as the trial logs it."""

    q: FloatArray
    q_setpoint: FloatArray
    motor_rad: FloatArray
    tensions: FloatArray
    truth_loads: list[Any]
    in_contact: bool


def run_trial(
    study: StudyDefinition,
    robot: Robot,
    scene: Scene,
    condition: str,
    operator: Operator,
    seed: int,
    log: Any | None = None,
    plant: Plant | None = None,
) -> dict[str, Any]:
    """Run one trial; returns the record's measured fields. ``log``: a
    :class:`cathsense.io.recording.Recorder` that gets every signal of every step (see
    :func:`_log_step`), or None. ``plant``: default the runtime's quasi-static plant in
    the scene's runtime scene (:class:`cathsense.study.plant.RuntimePlant`)."""
    rng = np.random.default_rng(seed)
    q_set = np.radians(np.array(scene.q_deg, dtype=float))
    c = scene.contact_unit - 1
    if plant is None:
        plant = RuntimePlant(robot, runtime_scene(scene, robot), study.tension_noise_N, rng)
    # rod Jacobians rebuilt in the tick, not in a worker thread: a trial replays exactly
    estimator = ContactEstimator(
        robot,
        EstimatorConfig(
            tension_noise_N=study.tension_noise_N, release_debounce=study.release_debounce
        ),
        rod_background=False,
    )
    settings = render_settings(study)
    state = RenderState()
    fb = study.feedback
    glove = open_glove() if condition == "vibrotactile" else None
    operator.begin_trial(condition, int(rng.integers(2**63)))
    dt = study.dt_ms * 1e-3
    n_max = math.ceil(study.trial_timeout_s / dt)
    max_truth = max_est = 0.0
    initial_truth = 0.0
    path_len = 0.0
    tip_prev: FloatArray | None = None
    ended_by = "timeout"
    free_at_end = False
    on_steps = 0
    master_dir: Any = None
    t = 0.0
    k = 0
    try:
        for k in range(n_max + 1):
            t = k * dt
            out = plant.step(q_set)
            if k == 0 and not out.in_contact:
                raise ValueError(f"scene {scene.name!r}: the driven unit starts out of contact")
            q = out.q  # where the robot is (the loop's measured joint variables)
            frames = forward(robot, q)
            tip = frames[-1, :3, 3]
            if tip_prev is not None:
                path_len += float(np.linalg.norm(tip - tip_prev))
            tip_prev = tip
            truth_tq = truth_torque(robot, q, out.truth_loads)
            truth = float(np.max(np.linalg.norm(truth_tq, axis=1)))
            est = estimator.update(q, out.tensions, t)
            rendered = render_torque(est)
            tq = rendered.torque_base_Nm
            est_mag = float(np.linalg.norm(tq))
            max_truth = max(max_truth, truth)
            max_est = max(max_est, est_mag)
            if k == 0:
                initial_truth = truth
            glove_cmd: GloveCommand | None = None
            master_tau: FloatArray | None = None
            if condition == "vibrotactile":
                units = [UnitTorque(est.contact_unit, tq)] if est.contact_unit else []
                state, glove_cmd = step(settings, state, units, t)
                assert glove is not None
                glove.send(glove_cmd)
                on_steps += any(a > 0 for a in glove_cmd.amplitude)
            else:
                master_tau, master_dir = master_torque(
                    study, tq, bool(est.contact_unit), master_dir
                )
                on_steps += bool(np.any(master_tau))
            cue = Cue(t, glove_cmd, master_tau, fb.torque_gain, fb.glove_k_Hz_per_Nmm)
            action = operator.step(cue, dt)
            if log is not None:
                shot = _Step(q, q_set, out.motor_rad, out.tensions, out.truth_loads, out.in_contact)
                _log_step(
                    log, robot, t, shot, truth_tq, est, tq, glove_cmd, master_tau, action, k == 0
                )
            if action.end:
                ended_by = "end"
                free_at_end = not out.in_contact
                break
            delta = np.asarray(action.master_delta_rad, dtype=float)
            if delta.shape != (3,) or not np.all(np.isfinite(delta)):
                raise ValueError("operator: master_delta_rad must be a finite (3,) vector")
            # the master moves the driven unit's set-point (frame of the set-point's shape)
            q_set = apply_master(robot, q_set, c, delta, forward(robot, q_set))
            if log is not None:
                # the master as the runtime would read it: the driven unit's joint target
                alpha, beta = float(q_set[c, 0]), float(q_set[c, 1])
                log.master_input(MasterInput(t, "joint", c, (alpha, beta)))
        else:
            free_at_end = not out.in_contact
        if log is not None:
            log.write("/trial/event", t, {"event": ended_by, "free_at_end": bool(free_at_end)})
    finally:
        if glove is not None:
            glove.send(ALL_OFF)
            glove.close()
    return {
        "ended_by": ended_by,
        "completion_time_s": round(t, 6),
        "free_at_end": bool(free_at_end),
        "max_torque_truth_Nmm": max_truth * 1e3,
        "max_torque_est_Nmm": max_est * 1e3,
        "initial_torque_truth_Nmm": initial_truth * 1e3,
        "path_length_mm": path_len * 1e3,
        "final_q_deg": np.degrees(out.q).round(4).tolist(),
        "feedback_on_fraction": on_steps / (k + 1),
        "steps": k + 1,
    }
