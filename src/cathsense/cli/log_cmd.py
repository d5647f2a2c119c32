"""``cathsense log``: inspect and export MCAP recordings.

    cathsense log info LOG.mcap
    cathsense log export LOG.mcap --csv DIR [--joints] [--tensions] [--no-channels]
    cathsense log export LOG.mcap --parquet DIR [--compression zstd]  # needs pyarrow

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
tables are written by Arrow's CSV and Parquet writers, several at once in threads.
Parquet is snappy-compressed by default (quick to write and read; pandas, polars,
duckdb and MATLAB open it); ``--compression zstd`` writes files ~2.4× smaller for
~10–30 % more CPU (``lz4``, ``none`` also). A log cut short by a crash is
exported up to its last complete chunk, with a warning.
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from functools import partial, wraps
from pathlib import Path
from typing import TYPE_CHECKING, Any, ParamSpec

import click
import numpy as np

from cathsense.cli.common import CLIError, emit_json
from cathsense.io.parquet_codecs import PARQUET_CODECS, PARQUET_COMPRESSION

if TYPE_CHECKING:
    from cathsense.io.export import Table

_P = ParamSpec("_P")


def _open_log(path: str) -> Any:
    from cathsense.io.recording import LogReader, RecordingError

    try:
        return LogReader(path)
    except RecordingError as exc:
        raise CLIError(str(exc)) from None


def _without_gc(command: Callable[_P, None]) -> Callable[_P, None]:
    """``command`` run with Python's cyclic GC off (an export makes few cycles, and a
    collection walks every imported module)."""

    @wraps(command)
    def run(*args: _P.args, **kwargs: _P.kwargs) -> None:
        collecting = gc.isenabled()
        gc.disable()
        try:
            command(*args, **kwargs)
        finally:
            if collecting:
                gc.enable()

    return run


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
    help="Write Parquet to this directory (snappy-compressed; see --compression).",
)
@click.option(
    "--compression",
    type=click.Choice(PARQUET_CODECS),
    default=PARQUET_COMPRESSION,
    show_default=True,
    help="Parquet codec: snappy is the quickest to write and read; zstd files are ~2.4× "
    "smaller. Every reader of Parquet (pandas, polars, duckdb) opens either.",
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
@_without_gc
def export(
    log_path: str,
    csv_dir: str | None,
    parquet_dir: str | None,
    joints: bool,
    use_tensions: bool,
    no_channels: bool,
    compression: str,
) -> None:
    """Write the estimator's input table (and one table per channel) from LOG.mcap."""
    from cathsense.io.export import TableWriter, block_table, json_messages_table
    from cathsense.io.mcap_schema import BLOCKS

    if (csv_dir is None) == (parquet_dir is None):
        raise CLIError("export: give exactly one of --csv DIR or --parquet DIR")
    if compression != PARQUET_COMPRESSION and parquet_dir is None:
        raise CLIError("export: --compression is for --parquet")
    fmt, out_dir = ("csv", csv_dir) if csv_dir is not None else ("parquet", parquet_dir)
    assert out_dir is not None
    reader = _open_log(log_path)
    warned = bool(reader.truncated)
    if warned:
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

    # the file is read once, for the channels this export needs
    # (the /plot/ channels repeat /estimate and /glove/command for Foxglove's plots)
    blocks = [
        tp for tp in BLOCKS if tp in reader.block_topics and reader.channels[tp].message_count
    ]
    json_topics = [
        tp
        for tp, c in reader.channels.items()
        if c.message_encoding == "json" and c.message_count and not tp.startswith("/plot/")
    ]
    if no_channels:
        blocks = [tp for tp in blocks if tp == "/robot/motor_state" or use_tensions]
        json_topics = []
    msgs = reader.collect(blocks + json_topics)
    if reader.truncated and not warned:  # a damaged chunk in a complete file
        click.echo(f"warning: {reader.truncated}", err=True)
    others = [tp for tp in blocks if tp != "/robot/motor_state"] if not no_channels else []
    path = out / f"estimator_input.{fmt}"
    # The block channels are decoded here, one after the other (Python work: in threads
    # they would contend for the GIL), all before the first is written (decoding while
    # the writers ran took ~3x as long: their Python parts and this thread took turns
    # at the GIL); the JSON channels are parsed in those threads (Arrow's
    # reader releases the GIL), the largest first, from the start where no error can
    # follow (else after the checks of the estimator input).
    by_size = sorted(json_topics, key=lambda tp: -sum(len(d) for _, d in msgs[tp]))
    with TableWriter(fmt, compression=compression) as writer:
        early = [] if joints or use_tensions else by_size
        for tp in early:
            make = partial(json_messages_table, [d for _, d in msgs[tp]])
            writer.submit(make, _table_path(out, tp, fmt))
        ms = reader.columns("/robot/motor_state", msgs["/robot/motor_state"])
        cols, data = _estimator_input(log_path, reader, msgs, ms, robot, use_tensions)
        tables = [(dict(zip(cols, data, strict=True)), path)]
        if not no_channels:
            tables.append((block_table(ms), _table_path(out, "/robot/motor_state", fmt)))
        for tp in sorted(others, key=lambda tp: -sum(len(d) for _, d in msgs[tp])):
            tables.append((block_table(reader.columns(tp, msgs[tp])), _table_path(out, tp, fmt)))
        for table, where in tables:
            writer.submit(partial(_built, table), where)
        for tp in by_size if not early else []:
            make = partial(json_messages_table, [d for _, d in msgs[tp]])
            writer.submit(make, _table_path(out, tp, fmt))
    n_tables = len(others) + len(json_topics) + (not no_channels)
    click.echo(
        f"wrote {path} ({len(data[0])} rows, {len(cols)} columns) and {n_tables} channel tables"
    )


def _estimator_input(
    log_path: str,
    reader: Any,
    msgs: dict[str, Any],
    ms: dict[str, Any],
    robot: Any,
    use_tensions: bool,
) -> tuple[list[str], list[np.ndarray]]:
    """The estimator input's column names and (n,) columns: views of the motor state's
    columns where every row is kept (no copy)."""
    from cathsense.util.estimator_columns import input_columns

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
    keep = None
    if robot is not None:
        from cathsense.kinematics import joints_from_motor_angles

        first = joints_from_motor_angles(robot, theta).reshape(len(t), -1)
    else:
        first = theta.reshape(len(t), -1)
    if tens is not None:
        k = _latest_at(tens["t_s"], t)
        keep = k >= 0
        second = tens["tensions_N"][np.maximum(k, 0)].reshape(len(t), -1)
    else:
        second = tau.reshape(len(t), -1)
    data = [t, *first.T, *second.T]
    if keep is not None and not keep.all():
        data = [v[keep] for v in data]
    cols = input_columns(n_units, robot is not None, use_tensions)
    return cols, [np.ascontiguousarray(v) for v in data]


def _built(table: Table) -> Table:
    return table


def _table_path(out: Path, topic: str, fmt: str) -> Path:
    return out / (topic.strip("/").replace("/", "_") + f".{fmt}")
