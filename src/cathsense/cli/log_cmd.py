"""``cathsense log``: inspect and export MCAP recordings.

    cathsense log info LOG.mcap
    cathsense log export LOG.mcap --csv DIR [--joints] [--tensions] [--no-channels]
    cathsense log export LOG.mcap --parquet DIR          # needs pyarrow (cathsense[export])

``export`` writes ``DIR/estimator_input.csv`` (or ``.parquet``), the input contract of
``cathsense estimate`` (i = unit 1…N from the base, j = cable 1…3), one row per
``/robot/motor_state`` sample:

- ``t_s``;
- ``motor_angle_u{i}_c{j}_rad`` (default), or with ``--joints`` ``alpha_u{i}_rad`` and
  ``beta_u{i}_rad`` from the motor angles through the robot stored in the log;
- ``motor_torque_u{i}_c{j}_Nm`` (default), or with ``--tensions`` ``tension_u{i}_c{j}_N``
  from ``/robot/tensions`` (the latest at or before each row; rows before the first
  tension sample are left out).

It also writes one flat table per recorded channel (``robot_motor_state.csv``, …; columns
such as ``position_rad_0_2`` = unit 1, cable 3) unless ``--no-channels``; the Foxglove
channels (``/tf``, ``/scene``, ``/plot/…``) are derived and left out. The 1 kHz block
channels are read as arrays (no per-sample Python work); with pyarrow installed the
tables are written by Arrow's CSV and Parquet writers. A log cut short by a crash is
exported up to its last complete chunk, with a warning.
"""

from __future__ import annotations

import csv
import json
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
                t: {
                    "schema": c.schema_name,
                    "encoding": c.message_encoding,
                    "messages": c.message_count,
                }
                for t, c in sorted(reader.channels.items())
            },
            "metadata": reader.metadata,
            "attachments": sorted(reader.attachments),
        }
    )


# -- tables ---------------------------------------------------------------------------------
Table = dict[str, Any]  # column name → (n,) array (float, int, bool) or list of str | None


def _block_table(cols: dict[str, Any]) -> Table:
    """A block channel's columns flattened: (n, N, 3) → ``name_i_j`` (0-based)."""
    out: Table = {}
    for name, v in cols.items():
        if isinstance(v, np.ndarray) and v.ndim == 3:
            for i in range(v.shape[1]):
                for j in range(v.shape[2]):
                    out[f"{name}_{i}_{j}"] = v[:, i, j]
        else:
            out[name] = v
    return out


def _json_table(items: list[dict[str, Any]]) -> Table:
    """JSON messages as columns, one key at a time: numeric arrays through numpy (None
    → NaN, a missing key → NaN), everything else through the generic flattening."""
    keys: dict[str, None] = {}
    for item in items:
        keys.update(dict.fromkeys(item))
    out: Table = {}
    for key in keys:
        vals = [m.get(key) for m in items]
        sample = next((v for v in vals if v is not None), None)
        if isinstance(sample, list):
            try:
                fill = np.full(np.shape(sample), np.nan)
                arr = np.array([fill if v is None else v for v in vals], dtype=float)
            except (ValueError, TypeError):
                arr = None
            if arr is not None and arr.ndim >= 2:
                flat = arr.reshape(len(vals), -1)
                for c, idx in enumerate(np.ndindex(*arr.shape[1:])):
                    out[key + "".join(f"_{i}" for i in idx)] = flat[:, c]
                continue
        if isinstance(sample, list | dict):
            rows: list[dict[str, Any]] = []
            for v in vals:
                f: dict[str, Any] = {}
                _flatten(key, v, f)
                rows.append(f)
            sub: dict[str, None] = {}
            for r in rows:
                sub.update(dict.fromkeys(r))
            out.update({k: [r.get(k) for r in rows] for k in sub})
        else:
            out[key] = vals
    return out


def _write_table(table: Table, path: Path, fmt: str) -> None:
    """Write ``table`` as CSV (floats in shortest round-trip form, NaN and None empty,
    booleans 1/0) or Parquet."""
    try:
        import pyarrow as pa
    except ImportError:
        pa = None
    if pa is None:
        if fmt == "parquet":
            raise CLIError("--parquet needs pyarrow: pip install cathsense[export]")
        cols = [np.asarray(v).tolist() if isinstance(v, np.ndarray) else v for v in table.values()]
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(table)
            for row in zip(*cols, strict=True):
                w.writerow([_fmt(v) for v in row])
        return
    arrays = {}
    for k, v in table.items():
        if isinstance(v, np.ndarray):
            if v.dtype == bool and fmt == "csv":
                v = v.astype(np.int8)
            arrays[k] = pa.array(v, from_pandas=v.dtype.kind == "f")  # NaN → null
        else:
            vals = [(int(x) if fmt == "csv" else x) if isinstance(x, bool) else x for x in v]
            vals = [None if isinstance(x, float) and not math.isfinite(x) else x for x in vals]
            try:
                arrays[k] = pa.array(vals)
            except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: as text
                arrays[k] = pa.array([None if x is None else str(x) for x in vals])
    t = pa.table(arrays)
    if fmt == "parquet":
        import pyarrow.parquet as pq

        pq.write_table(t, path, compression="snappy")
        return
    import pyarrow.csv as pc

    with open(path, "wb") as f:
        f.write((",".join(table) + "\n").encode())
        pc.write_csv(t, f, pc.WriteOptions(include_header=False, quoting_style="needed"))


def _latest_at(t_src: np.ndarray, t_rows: np.ndarray) -> np.ndarray:
    """Index of the latest ``t_src`` at or before each row (−1: none yet)."""
    return np.searchsorted(t_src, t_rows + 1e-9, side="right") - 1


@log.command()
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(dir_okay=False))
@click.option(
    "--csv", "csv_dir", type=click.Path(file_okay=False), help="Write CSV to this directory."
)
@click.option(
    "--parquet",
    "parquet_dir",
    type=click.Path(file_okay=False),
    help="Write Parquet to this directory.",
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
@click.option(
    "--no-channels", is_flag=True, help="Only the estimator input, no per-channel tables."
)
def export(
    log_path: str,
    csv_dir: str | None,
    parquet_dir: str | None,
    joints: bool,
    use_tensions: bool,
    no_channels: bool,
) -> None:
    """Write the estimator's input table (and one table per channel) from LOG.mcap."""
    from cathsense.estimation.logcsv import input_columns
    from cathsense.io.mcap_schema import BLOCKS

    if (csv_dir is None) == (parquet_dir is None):
        raise CLIError("export: give exactly one of --csv DIR or --parquet DIR")
    fmt, out_dir = ("csv", csv_dir) if csv_dir is not None else ("parquet", parquet_dir)
    assert out_dir is not None
    reader = _open_log(log_path)
    if reader.truncated:
        click.echo(f"warning: {reader.truncated}", err=True)
    info = reader.channels.get("/robot/motor_state")
    if info is None or not info.message_count:
        raise CLIError(f"{log_path}: no /robot/motor_state messages to export")
    robot = None
    if joints:
        robot = reader.robot()
        if robot is None:
            raise CLIError(f"{log_path}: --joints needs the robot description (robot.json)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    # the file is read once: every channel the export needs
    # (the /plot/ channels repeat /estimate and /glove/command for Foxglove's plots)
    blocks = [tp for tp in BLOCKS if tp in reader.channels and reader.channels[tp].message_count]
    json_topics = [
        tp
        for tp, c in reader.channels.items()
        if c.message_encoding == "json" and c.message_count and not tp.startswith("/plot/")
    ]
    msgs = reader.collect(blocks + ([] if no_channels else json_topics))
    ms = reader.columns("/robot/motor_state", msgs["/robot/motor_state"])
    t, theta, tau = ms["t_s"], ms["position_rad"], ms["torque_Nm"]
    n_units = theta.shape[1]
    if robot is not None and robot.n_units != n_units:
        raise CLIError(
            f"{log_path}: robot.json has {robot.n_units} units, motor states have {n_units}"
        )
    tens = (
        reader.columns("/robot/tensions", msgs.get("/robot/tensions", [])) if use_tensions else None
    )
    if tens is not None and not len(tens["t_s"]):
        raise CLIError(f"{log_path}: --tensions but no /robot/tensions messages")
    keep = np.ones(len(t), dtype=bool)
    if joints:
        from cathsense.kinematics import joints_from_motor_angles

        assert robot is not None
        first = joints_from_motor_angles(robot, theta).reshape(len(t), -1)
    else:
        first = theta.reshape(len(t), -1)
    if tens is not None:
        k = _latest_at(tens["t_s"], t)
        keep = k >= 0
        second = tens["tensions_N"][np.maximum(k, 0)].reshape(len(t), -1)
    else:
        second = tau.reshape(len(t), -1)
    cols = input_columns(n_units, joints, use_tensions)
    data = np.concatenate([t[:, None], first, second], axis=1)[keep]
    path = out / f"estimator_input.{fmt}"
    _write_table({c: data[:, i] for i, c in enumerate(cols)}, path, fmt)
    n_tables = 0
    if not no_channels:
        tables: dict[str, Table] = {
            tp: _block_table(ms if tp == "/robot/motor_state" else reader.columns(tp, msgs[tp]))
            for tp in blocks
        }
        for tp in json_topics:
            tables[tp] = _json_table([json.loads(bytes(d)) for _, d in msgs[tp]])
        for topic, table in tables.items():
            _write_table(table, out / (topic.strip("/").replace("/", "_") + f".{fmt}"), fmt)
        n_tables = len(tables)
    click.echo(
        f"wrote {path} ({int(keep.sum())} rows, {len(cols)} columns) and {n_tables} channel tables"
    )
