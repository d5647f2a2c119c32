"""``cathsense estimate`` and ``cathsense calibrate`` (baseline part)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from cathsense.cli.common import CLIError, emit_json, get_robot, robot_option
from cathsense.estimation import ContactEstimator, EstimatorConfig, estimate_batch
from cathsense.estimation.calibration import fit_calibration, load_calibration
from cathsense.estimation.logcsv import format_output, parse_input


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
def estimate(
    robot_name: str,
    in_path: Path,
    out_path: Path,
    baseline: str,
    tare_rows: int,
    calibration: Path | None,
    tension_noise_n: float,
    no_point: bool,
) -> None:
    """Estimate contacts from a log of joint variables (or motor angles) and tensions."""
    robot = get_robot(robot_name)
    data = parse_input(_read(in_path), robot, source=str(in_path))
    config = EstimatorConfig(tension_noise_N=tension_noise_n, solve_point=not no_point)
    calib_fn = None
    if baseline == "calibrated":
        if calibration is None:
            raise CLIError("--baseline calibrated needs --calibration FILE")
        calib_fn = load_calibration(calibration).baseline(robot)
    est = ContactEstimator(robot, config, baseline=baseline, calibration=calib_fn)  # type: ignore[arg-type]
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
    result = estimate_batch(est, data.t_s, data.q, data.tensions)
    try:
        out_path.write_text(format_output(result), encoding="utf-8")
    except OSError as exc:
        raise CLIError(f"{out_path}: cannot write: {exc}") from None
    emit_json(
        {
            "rows": int(result.t_s.shape[0]),
            "invalid_rows": int((~result.valid).sum()),
            "contact_rows": int((result.contact_unit > 0).sum()),
            "units_in_contact": sorted({int(u) for u in result.contact_unit if u > 0}),
            "out": str(out_path),
        }
    )


@click.command()
@robot_option
@click.option(
    "--in", "in_path", required=True, type=click.Path(path_type=Path), help="Free-motion log CSV."
)
@click.option(
    "--out", "out_path", required=True, type=click.Path(path_type=Path), help="Calibration JSON."
)
def calibrate(robot_name: str, in_path: Path, out_path: Path) -> None:
    """Fit the `calibrated` baseline from a recorded contact-free sweep."""
    robot = get_robot(robot_name)
    data = parse_input(_read(in_path), robot, source=str(in_path))
    ok = np.all(np.isfinite(data.q), axis=(1, 2)) & np.all(np.isfinite(data.tensions), axis=(1, 2))
    cal = fit_calibration(robot, data.q[ok], data.tensions[ok])
    cal.save(out_path)
    emit_json(
        {"samples": cal.samples, "rms_Nmm": (cal.rms_Nm * 1e3).tolist(), "out": str(out_path)}
    )
