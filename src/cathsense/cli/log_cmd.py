"""``cathsense log``: inspect and export MCAP recordings.

    cathsense log info LOG.mcap
    cathsense log export LOG.mcap --csv DIR [--joints] [--tensions]

``export`` writes ``DIR/estimator_input.csv``, the input contract of ``cathsense
estimate`` (i = unit 1…N from the base, j = cable 1…3), one row per
``/robot/motor_state`` message:

- ``t_s``;
- ``motor_angle_u{i}_c{j}_rad`` (default), or with ``--joints`` ``alpha_u{i}_rad`` and
  ``beta_u{i}_rad`` from the motor angles through the robot stored in the log;
- ``motor_torque_u{i}_c{j}_Nm`` (default), or with ``--tensions`` ``tension_u{i}_c{j}_N``
  from ``/robot/tensions`` (the latest at or before each row).

It also writes one flat CSV per channel (``robot_motor_state.csv``, …) for analysis.
A log cut short by a crash is exported up to its last complete chunk, with a warning.
"""

from __future__ import annotations

import bisect
import csv
import math
from pathlib import Path
from typing import Any

import click
import numpy as np

from cathsense.cli.common import CLIError, emit_json


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, list):
        for k, v in enumerate(value):
            _flatten(f"{prefix}_{k}", v, out)
    elif isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}_{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value


def _open_log(path: str) -> Any:
    from cathsense.io.recording import LogReader, RecordingError

    try:
        return LogReader(path)
    except RecordingError as exc:
        raise CLIError(str(exc)) from None


@click.group()
def log() -> None:
    """Inspect and export MCAP recordings of runs."""


@log.command()
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(dir_okay=False))
def info(log_path: str) -> None:
    """List channels, message counts, metadata and attachments as JSON."""
    reader = _open_log(log_path)
    emit_json(
        {
            "file": log_path,
            "truncated": reader.truncated,
            "channels": {
                t: {"schema": c.schema_name, "messages": c.message_count}
                for t, c in sorted(reader.channels.items())
            },
            "metadata": reader.metadata,
            "attachments": sorted(reader.attachments),
        }
    )


def estimator_columns(n_units: int, joints: bool, tensions: bool) -> list[str]:
    """The column names ``export`` writes, in order."""
    cols = ["t_s"]
    units = range(1, n_units + 1)
    if joints:
        for i in units:
            cols += [f"alpha_u{i}_rad", f"beta_u{i}_rad"]
    else:
        cols += [f"motor_angle_u{i}_c{j}_rad" for i in units for j in (1, 2, 3)]
    if tensions:
        cols += [f"tension_u{i}_c{j}_N" for i in units for j in (1, 2, 3)]
    else:
        cols += [f"motor_torque_u{i}_c{j}_Nm" for i in units for j in (1, 2, 3)]
    return cols


@log.command()
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(dir_okay=False))
@click.option(
    "--csv",
    "csv_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="Output directory (created if missing).",
)
@click.option(
    "--joints", is_flag=True, help="Write alpha/beta per unit (needs the robot stored in the log)."
)
@click.option(
    "--tensions",
    "use_tensions",
    is_flag=True,
    help="Write cable tensions from /robot/tensions instead of motor torques.",
)
def export(log_path: str, csv_dir: str, joints: bool, use_tensions: bool) -> None:
    """Write the estimator's input CSV (and one CSV per channel) from LOG.mcap."""
    reader = _open_log(log_path)
    if reader.truncated:
        click.echo(f"warning: {reader.truncated}", err=True)
    if (
        "/robot/motor_state" not in reader.channels
        or not reader.channels["/robot/motor_state"].message_count
    ):
        raise CLIError(f"{log_path}: no /robot/motor_state messages to export")
    robot = None
    if joints:
        robot = reader.robot()
        if robot is None:
            raise CLIError(f"{log_path}: --joints needs the robot description (robot.json)")
    out = Path(csv_dir)
    out.mkdir(parents=True, exist_ok=True)

    states: list[tuple[float, Any, Any]] = []
    tension_t: list[float] = []
    tension_v: list[Any] = []
    per_topic: dict[str, list[dict[str, Any]]] = {}
    for topic, t_s, msg in reader.messages():
        if topic == "/robot/motor_state":
            states.append((t_s, msg["position_rad"], msg["torque_Nm"]))
        elif topic == "/robot/tensions":
            tension_t.append(t_s)
            tension_v.append(msg["tensions_N"])
        flat: dict[str, Any] = {}
        _flatten("", msg, flat)
        per_topic.setdefault(topic, []).append(flat)
    if use_tensions and not tension_t:
        raise CLIError(f"{log_path}: --tensions but no /robot/tensions messages")

    n_units = len(states[0][1])
    for k, (t_s, pos, tau) in enumerate(states):
        if len(pos) != n_units or any(len(r) != 3 for r in pos) or len(tau) != n_units:
            raise CLIError(
                f"{log_path}: /robot/motor_state message {k + 1} (t={t_s}) has a "
                f"different shape than the first ({n_units}×3)"
            )
    if robot is not None and robot.n_units != n_units:
        raise CLIError(
            f"{log_path}: robot.json has {robot.n_units} units, motor states have {n_units}"
        )

    cols = estimator_columns(n_units, joints, use_tensions)
    rows = 0
    path = out / "estimator_input.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for t_s, pos, tau in states:
            theta = np.array(pos, dtype=float)
            if joints:
                from cathsense.kinematics import joints_from_motor_angles

                assert robot is not None
                first = list(joints_from_motor_angles(robot, theta).ravel())
            else:
                first = list(theta.ravel())
            if use_tensions:
                k = bisect.bisect_right(tension_t, t_s + 1e-9) - 1
                if k < 0:
                    continue  # no tension sample yet
                second = list(np.array(tension_v[k], dtype=float).ravel())
            else:
                second = list(np.array(tau, dtype=float).ravel())
            w.writerow([_fmt(float(t_s))] + [_fmt(float(v)) for v in first + second])
            rows += 1
    for topic, items in per_topic.items():
        keys: list[str] = []
        for item in items:
            keys += [k for k in item if k not in keys]
        name = topic.strip("/").replace("/", "_") + ".csv"
        with open(out / name, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(keys)
            for item in items:
                w.writerow([_fmt(item.get(k)) for k in keys])
    click.echo(f"wrote {path} ({rows} rows, {len(cols)} columns) and {len(per_topic)} channel CSVs")
