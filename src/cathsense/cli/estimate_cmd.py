"""``cathsense estimate`` and ``cathsense calibrate`` (baseline part)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click
import numpy as np
from numpy.typing import NDArray

from cathsense.cli.common import CLIError, emit_json, get_robot, refine_option, robot_option
from cathsense.estimation import (
    BatchEstimate,
    ConstantCurvatureObservation,
    ContactEstimator,
    EstimatorConfig,
    ObservationModel,
    estimate_batch,
)
from cathsense.estimation.calibration import (
    CalibrationError,
    fit_calibration,
    load_calibration,
)
from cathsense.estimation.drive import DriveObserver, DriveParams, ObserverConfig
from cathsense.estimation.estimator import check_sample
from cathsense.estimation.friction import FrictionCompensation
from cathsense.estimation.logcsv import (
    EstimatorInput,
    describe_invalid,
    format_output,
    input_columns,
    parse_input,
)
from cathsense.kinematics import joints_from_motor_angles
from cathsense.render.policy import append_render_columns
from cathsense.robot import Robot
from cathsense.util.types import FloatArray


def observation_model(robot: Robot, name: str) -> ObservationModel:
    """The observation model named on the command line."""
    if name == "cosserat":
        from cathsense.sim.linearise import CosseratObservationModel

        return CosseratObservationModel(robot)
    return ConstantCurvatureObservation(robot, form="base" if name == "cc-base" else "mean")


def _check_invalid(
    data: EstimatorInput,
    valid: NDArray[np.bool_],
    robot: Robot,
    source: str,
    fate: str = "the estimate is held over them",
) -> None:
    """No valid sample: an error. Some invalid: one warning line naming the first one's cell.

    ``valid`` (T,) is the estimator's verdict per sample (its ``check_sample`` policy).
    """
    bad = np.flatnonzero(~valid)
    if bad.size == 0:
        return
    first = describe_invalid(data, int(bad[0]), robot, source)
    if bad.size == valid.shape[0]:
        raise CLIError(f"{first}: every one of the {bad.size} samples is invalid")
    click.echo(
        f"warning: {first}: {bad.size} of {valid.shape[0]} samples invalid, {fate}",
        err=True,
    )


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CLIError(f"{path}: cannot read: {exc}") from None


@click.command()
@robot_option
@click.option(
    "--in", "in_path", required=True, type=click.Path(path_type=Path), help="Input log CSV."
)
@click.option(
    "--out", "out_path", required=True, type=click.Path(path_type=Path), help="Output CSV."
)
@click.option(
    "--baseline",
    type=click.Choice(["model", "tare", "calibrated"]),
    default="model",
    show_default=True,
)
@click.option(
    "--tare-rows", type=int, default=100, show_default=True, help="Contact-free rows for tare."
)
@click.option(
    "--calibration",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Calibration JSON (`cathsense calibrate`); implies --baseline calibrated.",
)
@click.option(
    "--tension-noise-n",
    type=float,
    default=EstimatorConfig.tension_noise_N,
    show_default=True,
    help="Std of one cable's tension reading (N); sets the significance test.",
)
@click.option("--no-point", is_flag=True, help="Skip the force-and-point solve.")
@click.option(
    "--model",
    "model_name",
    type=click.Choice(["rod", "cc-mean", "cc-base", "cosserat"]),
    default="rod",
    show_default=True,
    help="rod: the nonlinear rod model with torsion, converged on every sample (assumes "
    "the cable lengths are held, i.e. position control; the linear solve is its start, "
    "and its fallback where a rod solve fails: column model_status). Linear models: "
    "constant-curvature mean form (eq. 17), the article's base form, or the linearised "
    "Cosserat rod (~10 ms per new configuration).",
)
@click.option(
    "--drive-model/--no-drive-model",
    default=False,
    show_default=True,
    help="Read the tensions through each motor's dynamics (the robot's [drive], or the "
    "calibration's), with a per-sample tension std in the significance test, as the live "
    "loop does (needs the motor angles and torques, sampled as the loop samples them).",
)
@refine_option(
    "Deprecated, no effect: the default --model rod solves every sample on the rod model."
)
@click.option(
    "--refine-every",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Deprecated, no effect (every sample is solved on the rod model).",
)
def estimate(
    robot_name: str,
    in_path: Path,
    out_path: Path,
    baseline: str,
    tare_rows: int,
    calibration: Path | None,
    tension_noise_n: float,
    no_point: bool,
    model_name: str,
    drive_model: bool,
    refine: str,
    refine_every: int,
) -> None:
    """Estimate contacts from a log of joint variables (or motor angles) and tensions.

    By default every in-contact sample's hypotheses (the pure end-disk moment, and the
    point force for a contact on unit 2 or beyond) are solved to convergence on the
    nonlinear rod model, which models the backbone's torsion (PHYSICS.md §4b).
    """
    if refine != "none" or refine_every != 1:
        click.echo(
            "note: --refine and --refine-every are deprecated and have no effect: "
            "--model rod (the default) solves every sample on the rod model",
            err=True,
        )
    if calibration is not None:
        given = click.get_current_context().get_parameter_source("baseline")
        if given is click.core.ParameterSource.DEFAULT:
            baseline = "calibrated"  # the file is the calibrated baseline
        elif baseline != "calibrated":
            raise CLIError(f"--calibration: only with --baseline calibrated (got {baseline})")
    if not (math.isfinite(tension_noise_n) and tension_noise_n > 0):
        raise CLIError(f"--tension-noise-n: must be finite and > 0 (got {tension_noise_n})")
    robot = get_robot(robot_name)
    text = _read(in_path)
    data = parse_input(text, robot, source=str(in_path))
    config = EstimatorConfig(tension_noise_N=tension_noise_n, solve_point=not no_point)
    calib_fn = None
    friction: FrictionCompensation | None = None
    if baseline == "calibrated":
        if calibration is None:
            raise CLIError("--baseline calibrated needs --calibration FILE")
        cal = load_calibration(calibration)
        calib_fn = cal.baseline(robot)
        friction = cal.friction_compensation()  # a version-2 file with μ compensates friction
    est = ContactEstimator(
        robot,
        config,
        observation=None if model_name == "rod" else observation_model(robot, model_name),
        baseline=baseline,  # type: ignore[arg-type]
        calibration=calib_fn,
        friction=friction,
        model="rod" if model_name == "rod" else "linear",
        converge=True,
    )
    if baseline == "tare":
        if not 1 <= tare_rows <= data.t_s.shape[0]:
            raise CLIError(
                f"--tare-rows {tare_rows}: must lie in 1…{data.t_s.shape[0]} (rows in log)"
            )
        tare = data.tensions[:tare_rows]
        if not np.all(np.isfinite(tare)):
            raise CLIError(
                f"--tare-rows {tare_rows}: the tare rows contain empty or non-finite tensions"
            )
        est.tare(tare)
    drive = None
    if drive_model and not has_motor_columns(text, robot):
        raise CLIError(f"--drive-model: {in_path}: needs the motor angle and torque columns")
    if drive_model:
        params = None if calibration is None else load_calibration(calibration).drive_params()
        drive = read_through_drive(robot, data.t_s, *motor_columns(text, robot, str(in_path)),
                                   params, tension_noise_n)  # fmt: skip
    if drive is None:
        result: BatchEstimate = estimate_batch(est, data.t_s, data.q, data.tensions)
    else:
        q, T, T_std = drive
        estimates = [
            est.update(q[k], T[k], float(data.t_s[k]), tension_std_N=T_std[k])
            for k in range(data.t_s.shape[0])
        ]
        result = BatchEstimate.from_estimates(estimates, robot.n_units, friction is not None)
    _check_invalid(data, result.valid, robot, str(in_path))
    try:
        out_path.write_text(append_render_columns(format_output(result), result), encoding="utf-8")
    except OSError as exc:
        raise CLIError(f"{out_path}: cannot write: {exc}") from None
    summary: dict[str, Any] = {
        "rows": int(result.t_s.shape[0]),
        "invalid_rows": int((~result.valid).sum()),
        "contact_rows": int((result.contact_unit > 0).sum()),
        "units_in_contact": sorted({int(u) for u in result.contact_unit if u > 0}),
        "out": str(out_path),
    }
    summary["model"] = model_name
    summary["drive_model"] = drive is not None
    if result.model_status is not None:
        summary["fallback_rows"] = int((result.model_status == "rod-fallback-linear").sum())
    emit_json(summary)


@click.command()
@robot_option
@click.option(
    "--in", "in_path", required=True, type=click.Path(path_type=Path), help="Free-motion log CSV."
)
@click.option(
    "--out", "out_path", required=True, type=click.Path(path_type=Path), help="Calibration JSON."
)
@click.option(
    "--friction/--no-friction",
    default=False,
    show_default=True,
    help="Identify the cable friction μ (needs a back-and-forth sweep, in time order).",
)
@click.option(
    "--stiffness/--no-stiffness",
    default=True,
    show_default=True,
    help="Identify each unit's stiffness correction (needs every unit bent).",
)
@click.option(
    "--shaft-wrap-deg",
    type=float,
    default=0.0,
    show_default=True,
    help="The catheter shaft's wrap angle, added to every cable's wrap (deg).",
)
@click.option(
    "--drive/--no-drive",
    default=False,
    show_default=True,
    help="Identify each motor's inertia, viscous and Coulomb friction (needs motor angles "
    "and torques in the log, motion with changes of speed in both directions).",
)
@click.option(
    "--drive-pool",
    type=click.Choice(["all", "unit", "motor"]),
    default="all",
    show_default=True,
    help="With --drive: one J, b, τ_c for all motors, per unit, or per motor.",
)
def calibrate(
    robot_name: str,
    in_path: Path,
    out_path: Path,
    friction: bool,
    stiffness: bool,
    shaft_wrap_deg: float,
    drive: bool,
    drive_pool: str,
) -> None:
    """Fit friction, stiffness corrections and the residual baseline from a contact-free sweep.

    The log must be in time order: the sliding direction of each cable comes from
    successive samples. Reports the fit quality; refuses a sweep that does not excite
    what it must identify.
    """
    robot = get_robot(robot_name)
    if not (math.isfinite(shaft_wrap_deg) and shaft_wrap_deg >= 0):
        raise CLIError(f"--shaft-wrap-deg: must be finite and >= 0, got {shaft_wrap_deg}")
    text = _read(in_path)
    data = parse_input(text, robot, source=str(in_path))
    # the estimator's sample policy: a sample it would hold over is no calibration data
    ok = np.array(
        [check_sample(robot, q, T) is None for q, T in zip(data.q, data.tensions, strict=True)]
    )
    _check_invalid(data, ok, robot, str(in_path), "left out of the fit")
    drive_log = None
    if drive:
        th, tau = motor_columns(text, robot, str(in_path))
        ok &= np.all(np.isfinite(th), axis=(1, 2)) & np.all(np.isfinite(tau), axis=(1, 2))
        drive_log = (data.t_s[ok], th[ok], tau[ok])
    try:
        cal = fit_calibration(
            robot,
            data.q[ok],
            data.tensions[ok],
            friction=friction,
            stiffness=stiffness,
            shaft_wrap_rad=math.radians(shaft_wrap_deg),
            drive_log=drive_log,
            drive_pool=drive_pool,
        )
    except CalibrationError as exc:
        raise CLIError(f"{in_path}: {exc}") from None
    try:
        cal.save(out_path)
    except OSError as exc:
        raise CLIError(f"{out_path}: cannot write: {exc}") from None
    report: dict[str, Any] = {
        "samples": cal.samples,
        "rms_Nmm": (cal.rms_Nm * 1e3).tolist(),
        "out": str(out_path),
        "version": cal.version,
    }
    if cal.friction is not None:
        report["friction"] = cal.friction.to_json()
    if cal.stiffness_scale is not None and cal.stiffness_scale_std is not None:
        report["stiffness_scale"] = cal.stiffness_scale.tolist()
        report["stiffness_scale_std"] = cal.stiffness_scale_std.tolist()
        report["identifiable"] = (
            "stiffness_scale c_i = (K_i/K_desc)·(r_desc/r_i)^2: K_i and r_i are not separable "
            "from free motion; applied to K_i, r_i kept"
        )
    if cal.drive is not None:
        d = cal.drive
        report["drive"] = {
            "pool": drive_pool,
            "inertia_kg_m2": d.inertia_kg_m2.tolist(),
            "inertia_std": d.inertia_std.tolist(),
            "viscous_Nm_s_per_rad": d.viscous_Nm_s_per_rad.tolist(),
            "viscous_std": d.viscous_std.tolist(),
            "coulomb_Nm": d.coulomb_Nm.tolist(),
            "coulomb_std": d.coulomb_std.tolist(),
            "windows": d.windows.tolist(),
        }
    report["quality"] = cal.quality
    emit_json(report)


def has_motor_columns(text: str, robot: Robot) -> bool:
    """The log's header names every motor angle and motor torque."""
    header = {h.strip() for h in text.split("\n", 1)[0].split(",")}
    return set(input_columns(robot.n_units, joints=False, tensions=False)[1:]) <= header


def read_through_drive(
    robot: Robot,
    t_s: FloatArray,
    theta: FloatArray,
    tau: FloatArray,
    params: DriveParams | None,
    tension_noise_N: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(q (T, N, 2), tensions (T, N, 3), their std (T, N, 3)): the samples read through
    the drive model as the loop reads them (its observer; q from the same sample's motor
    angles and the observed tensions). A sample it cannot read is NaN (held over)."""
    obs = DriveObserver(
        params if params is not None else DriveParams.from_robot(robot),
        robot.actuation,
        ObserverConfig(tension_noise_N=tension_noise_N),
    )
    n_t, n = t_s.shape[0], robot.n_units
    q = np.full((n_t, n, 2), np.nan)
    T = np.full((n_t, n, 3), np.nan)
    T_std = np.full((n_t, n, 3), tension_noise_N)
    for k in range(n_t):
        r = obs.update(float(t_s[k]), theta[k], tau[k])
        if r.valid and np.all(np.isfinite(theta[k])):
            T[k], T_std[k] = r.tension_N, r.tension_std_N
            q[k] = joints_from_motor_angles(robot, theta[k], r.tension_N)
    return q, T, T_std


def motor_columns(text: str, robot: Robot, source: str) -> tuple[FloatArray, FloatArray]:
    """The log's motor angles and motor torques, (T, N, 3) each (empty cells NaN)."""
    import csv
    import io

    rows = list(csv.reader(io.StringIO(text)))
    header = [h.strip() for h in rows[0]] if rows else []
    cols = input_columns(robot.n_units, joints=False, tensions=False)[1:]
    missing = [c for c in cols if c not in header]
    if missing:
        raise CLIError(
            f"{source}: line 1: --drive needs the motor angles and torques: missing column "
            f"'{missing[0]}' (export the log without --joints and --tensions)"
        )
    idx = [header.index(c) for c in cols]
    body = [r for r in rows[1:] if r and any(c.strip() for c in r)]
    out = np.full((len(body), len(cols)), np.nan)
    for k, r in enumerate(body):
        for m, i in enumerate(idx):
            cell = r[i].strip() if i < len(r) else ""
            if cell and cell.lower() != "nan":
                try:
                    out[k, m] = float(cell)
                except ValueError:
                    raise CLIError(
                        f"{source}: row {k + 1}, column '{cols[m]}': not a number: {cell!r}"
                    ) from None
    n = robot.n_units
    return out[:, : 3 * n].reshape(-1, n, 3), out[:, 3 * n :].reshape(-1, n, 3)
