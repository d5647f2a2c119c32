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
from cathsense.estimation.friction import FrictionCompensation
from cathsense.estimation.logcsv import EstimatorInput, format_output, parse_input
from cathsense.estimation.rod_stream import StreamRefiner
from cathsense.render.policy import append_render_columns
from cathsense.robot import Robot

FloatArray = NDArray[np.float64]


def observation_model(robot: Robot, name: str) -> ObservationModel:
    """The observation model named on the command line."""
    if name == "cosserat":
        from cathsense.sim.linearise import CosseratObservationModel

        return CosseratObservationModel(robot)
    return ConstantCurvatureObservation(robot, form="base" if name == "cc-base" else "mean")


def _estimate_refined(
    est: ContactEstimator, data: EstimatorInput, refiner: StreamRefiner, friction: bool
) -> BatchEstimate:
    """The streaming estimator over the log, every in-contact sample through ``refiner``.

    The refinement is given the measured tensions (they only set the cables' torsional
    stiffening), not the friction-compensated ones the linear estimate used.
    """
    estimates = []
    for k in range(data.t_s.shape[0]):
        q, T = data.q[k], data.tensions[k]
        estimates.append(refiner(est.update(q, T, float(data.t_s[k])), q, T))
    return BatchEstimate.from_estimates(estimates, est.robot.n_units, friction)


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
    "--calibration", type=click.Path(path_type=Path), default=None, help="Calibration JSON."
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
    type=click.Choice(["cc-mean", "cc-base", "cosserat"]),
    default="cc-mean",
    show_default=True,
    help="Observation model: constant-curvature mean form (eq. 17), the article's base form, "
    "or the linearised Cosserat rod (torsion-aware; ~10 ms per new configuration).",
)
@refine_option(
    "Re-solve every in-contact sample on the nonlinear rod model (models backbone "
    "torsion, PHYSICS.md §4b; assumes the cable lengths are held, i.e. position control). "
    "Slow: 30–80 ms per refined sample with the force-and-point solve (3 units), "
    "~10 ms for the moment alone (--no-point or a contact on unit 1)."
)
@click.option(
    "--refine-every",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="With --refine rod: refine only every N-th in-contact sample and hold the last "
    "refined values in between (a refined sample takes up to ~80 ms).",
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
    refine: str,
    refine_every: int,
) -> None:
    """Estimate contacts from a log of joint variables (or motor angles) and tensions.

    --refine rod re-solves the linear estimate of every in-contact sample (the pure
    end-disk moment, and the point force for a contact on unit 2 or beyond) on the
    nonlinear rod model, which models the backbone's torsion (PHYSICS.md §4b) and
    assumes the cable lengths are held (a position-controlled robot). The output
    columns are the same; their values are the refined ones. A refined sample takes
    30–80 ms (force-and-point solve, 3 units), so this is for offline analysis;
    --refine-every N solves only every N-th in-contact sample and holds the refined
    values in between.
    """
    if refine == "none" and refine_every != 1:
        raise CLIError(f"--refine-every {refine_every}: needs --refine rod")
    robot = get_robot(robot_name)
    data = parse_input(_read(in_path), robot, source=str(in_path))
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
        observation=observation_model(robot, model_name),
        baseline=baseline,  # type: ignore[arg-type]
        calibration=calib_fn,
        friction=friction,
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
    refiner = None
    if refine == "rod":
        refiner = StreamRefiner(robot, tension_noise_n, refine_every)
        result = _estimate_refined(est, data, refiner, friction is not None)
    else:
        result = estimate_batch(est, data.t_s, data.q, data.tensions)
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
    if refiner is not None:
        summary["refine"] = {
            "model": refiner.model.name,
            "every": refine_every,
            "refined_rows": refiner.refined,
            "failed_rows": refiner.failed,
        }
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
def calibrate(
    robot_name: str,
    in_path: Path,
    out_path: Path,
    friction: bool,
    stiffness: bool,
    shaft_wrap_deg: float,
) -> None:
    """Fit friction, stiffness corrections and the residual baseline from a contact-free sweep.

    The log must be in time order: the sliding direction of each cable comes from
    successive samples. Reports the fit quality; refuses a sweep that does not excite
    what it must identify.
    """
    robot = get_robot(robot_name)
    if not (math.isfinite(shaft_wrap_deg) and shaft_wrap_deg >= 0):
        raise CLIError(f"--shaft-wrap-deg: must be finite and >= 0, got {shaft_wrap_deg}")
    data = parse_input(_read(in_path), robot, source=str(in_path))
    ok = np.all(np.isfinite(data.q), axis=(1, 2)) & np.all(np.isfinite(data.tensions), axis=(1, 2))
    try:
        cal = fit_calibration(
            robot,
            data.q[ok],
            data.tensions[ok],
            friction=friction,
            stiffness=stiffness,
            shaft_wrap_rad=math.radians(shaft_wrap_deg),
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
    report["quality"] = cal.quality
    emit_json(report)
