"""``cathsense estimate`` and ``cathsense calibrate`` (baseline part)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import click
import numpy as np
from numpy.typing import NDArray

from cathsense.cli.common import CLIError, emit_json, get_robot, refine_option, robot_option
from cathsense.estimation import (
    BatchEstimate,
    ConstantCurvatureObservation,
    ContactEstimate,
    ContactEstimator,
    EstimatorConfig,
    ObservationModel,
    dM_noise_std,
    estimate_batch,
)
from cathsense.estimation.calibration import (
    CalibrationError,
    fit_calibration,
    load_calibration,
)
from cathsense.estimation.friction import FrictionCompensation
from cathsense.estimation.logcsv import EstimatorInput, format_output, parse_input
from cathsense.estimation.rod_model import RodModel
from cathsense.estimation.rod_solve import refine_estimate
from cathsense.robot import Robot

FloatArray = NDArray[np.float64]


def observation_model(robot: Robot, name: str) -> ObservationModel:
    """The observation model named on the command line."""
    if name == "cosserat":
        from cathsense.sim.linearise import CosseratObservationModel

        return CosseratObservationModel(robot)
    return ConstantCurvatureObservation(robot, form="base" if name == "cc-base" else "mean")


class _RodRefiner:
    """Re-solves in-contact estimates on the rod model, every ``every``-th one.

    Between two refinements the last refined solution (torques, force, σ) is held on
    each in-contact sample, while dM, χ², validity and the contacted unit stay the
    sample's own. A change of the contacted unit (or of ``observable``) refines at once;
    a sample out of contact restarts the cadence. Where the last refinement failed
    (``refine_estimate`` kept the linear values), the samples until the next one report
    their own linear values. An invalid sample repeats the last valid output, as the
    streaming estimator holds its last valid estimate.
    """

    def __init__(self, robot: Robot, tension_noise_N: float, every: int) -> None:
        self.model = RodModel(robot)
        self.std = dM_noise_std(robot, tension_noise_N)
        self.every = every
        self.refined = 0  # rod solves that replaced the linear values
        self.failed = 0  # rod solves that kept them
        self._held: ContactEstimate | None = None  # the last refinement's result
        self._held_ok = False
        self._since = 0  # in-contact samples since the last refinement
        self._last: ContactEstimate | None = None  # the last valid sample's output

    def __call__(self, e: ContactEstimate, q: FloatArray, tensions: FloatArray) -> ContactEstimate:
        if not e.valid:
            return e if self._last is None else replace(self._last, t_s=e.t_s, valid=False)
        out = self._step(e, q, tensions)
        self._last = out
        return out

    def _step(self, e: ContactEstimate, q: FloatArray, tensions: FloatArray) -> ContactEstimate:
        if e.contact_unit == 0:
            self._held = None
            return e
        h = self._held
        same = h is not None and (h.contact_unit, h.observable) == (e.contact_unit, e.observable)
        if h is not None and same and self._since + 1 < self.every:
            self._since += 1
            if not self._held_ok:
                return e
            return replace(
                e,
                torque_local=h.torque_local,
                torque_base=h.torque_base,
                force_base=h.force_base,
                contact_s=h.contact_s,
                contact_s_std=h.contact_s_std,
                torque_origin_base=h.torque_origin_base,
            )
        r = refine_estimate(self.model, e, q, tensions, self.std)
        self._held, self._held_ok, self._since = r, r is not e, 0
        if r is e:
            self.failed += 1
        else:
            self.refined += 1
        return r


def _to_batch(
    estimates: Sequence[ContactEstimate], t_s: FloatArray, n_units: int, friction: bool
) -> BatchEstimate:
    """Per-sample estimates as a :class:`BatchEstimate` (NaN where not observable;
    ``friction_uncertain`` only with friction compensation, as in estimate_batch)."""
    n_t = len(estimates)
    out = BatchEstimate(
        t_s=np.asarray(t_s, dtype=float).copy(),
        valid=np.array([e.valid for e in estimates], dtype=bool),
        contact_unit=np.array([e.contact_unit for e in estimates], dtype=np.int64),
        dM=np.zeros((n_t, n_units, 2)),
        torque_local=np.zeros((n_t, 2)),
        torque_base=np.zeros((n_t, 3)),
        observable=np.array([e.observable for e in estimates], dtype=bool),
        force_base=np.full((n_t, 3), np.nan),
        contact_s=np.full(n_t, np.nan),
        contact_s_std=np.full(n_t, np.nan),
        torque_origin_base=np.full((n_t, 3), np.nan),
        friction_uncertain=(
            np.array([e.friction_uncertain for e in estimates], dtype=bool) if friction else None
        ),
    )
    for k, e in enumerate(estimates):
        out.dM[k] = e.dM
        out.torque_local[k] = e.torque_local
        out.torque_base[k] = e.torque_base
        if e.observable:
            if e.force_base is not None:
                out.force_base[k] = e.force_base
            if e.contact_s is not None:
                out.contact_s[k] = e.contact_s
            if e.contact_s_std is not None:
                out.contact_s_std[k] = e.contact_s_std
            if e.torque_origin_base is not None:
                out.torque_origin_base[k] = e.torque_origin_base
    return out


def _estimate_refined(
    est: ContactEstimator, data: EstimatorInput, refiner: _RodRefiner, friction: bool
) -> BatchEstimate:
    """The streaming estimator over the log, every in-contact sample through ``refiner``.

    The refinement is given the measured tensions (they only set the cables' torsional
    stiffening), not the friction-compensated ones the linear estimate used.
    """
    estimates = []
    for k in range(data.t_s.shape[0]):
        q, T = data.q[k], data.tensions[k]
        estimates.append(refiner(est.update(q, T, float(data.t_s[k])), q, T))
    return _to_batch(estimates, data.t_s, est.robot.n_units, friction)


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
    "Slow: ~0.1–0.25 s per refined sample with the force-and-point solve (3 units), "
    "~5–15 ms for the moment alone (--no-point or a contact on unit 1)."
)
@click.option(
    "--refine-every",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="With --refine rod: refine only every N-th in-contact sample and hold the last "
    "refined values in between (a refined sample takes up to ~0.25 s).",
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
    ~0.1–0.25 s (force-and-point solve, 3 units), so this is for offline analysis;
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
        refiner = _RodRefiner(robot, tension_noise_n, refine_every)
        result = _estimate_refined(est, data, refiner, friction is not None)
    else:
        result = estimate_batch(est, data.t_s, data.q, data.tensions)
    try:
        out_path.write_text(format_output(result), encoding="utf-8")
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
