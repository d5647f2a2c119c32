"""The estimator's CSV contract: input log columns and output estimate columns.

This module parses and formats text only; it lives beside the estimator because
the column names are part of the estimator's contract (issue 3). File access is
left to the caller (the CLI).

What is an error and what is an invalid sample: a log that cannot be read as a time
series is an error naming the line and the column (a missing column, a row with more
or fewer cells than the header, text that is not a number, an empty or non-finite
``t_s``, time going backwards). A sample the estimator cannot use is kept and marked
invalid, and the estimate is held over it, exactly as the live loop does (an empty or
``nan`` cell, ``inf``, a negative tension, β beyond its joint limit:
:func:`cathsense.estimation.estimator.check_sample`); :func:`describe_invalid` says
which cell made it so.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.errors import CathsenseError
from cathsense.estimation.estimator import BatchEstimate, check_sample
from cathsense.kinematics import joints_from_motor_angles
from cathsense.robot import Robot
from cathsense.statics import tensions_from_motor_torques
from cathsense.util.estimator_columns import input_columns
from cathsense.util.types import FloatArray


class LogFormatError(CathsenseError, ValueError):
    """A malformed log; the message names the file, the row and the column."""


@dataclass(frozen=True)
class EstimatorInput:
    """t_s (T,), q (T, N, 2) rad, tensions (T, N, 3) N.

    From :func:`parse_input` also: ``line`` (T,) each sample's line in the file,
    ``columns`` the input columns read (``input_columns`` order) and ``cells`` (T, C)
    their values (NaN where empty), so that a sample can be traced to its cells.
    """

    t_s: FloatArray
    q: FloatArray
    tensions: FloatArray
    line: NDArray[np.int64] | None = None
    columns: tuple[str, ...] = ()
    cells: FloatArray | None = None


_UNIT_COL = re.compile(r"^(?:alpha|beta|motor_angle|tension|motor_torque)_u(\d+)_")


def parse_input(text: str, robot: Robot, source: str = "<log>") -> EstimatorInput:
    """Parse an estimator input CSV. Empty or 'nan' cells become NaN (invalid samples)."""
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise LogFormatError(f"{source}: empty file, expected a header row") from None
    units_in_file = {int(m.group(1)) for h in header if (m := _UNIT_COL.match(h))}
    n = robot.n_units
    if units_in_file and units_in_file != set(range(1, n + 1)):
        raise LogFormatError(
            f"{source}: line 1: wrong unit count: columns name units "
            f"{sorted(units_in_file)}, robot '{robot.name}' has units 1…{n}"
        )
    names = set(header)
    joints = "alpha_u1_rad" in names or "beta_u1_rad" in names
    has_tension = "tension_u1_c1_N" in names
    need = input_columns(n, joints, has_tension)
    for col in need:
        if col not in names:
            raise LogFormatError(f"{source}: line 1: missing column '{col}'")
    idx = [header.index(c) for c in need]
    rows: list[list[float]] = []
    lines: list[int] = []
    t_prev, line_prev = -math.inf, 0
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        where = f"{source}: line {line_no} (row {line_no - 1})"
        if len(row) != len(header):
            if len(row) < len(header):
                raise LogFormatError(
                    f"{where}, column '{header[len(row)]}': missing: the row has "
                    f"{len(row)} cells, the header {len(header)}"
                )
            raise LogFormatError(f"{where}: {len(row)} cells, the header has {len(header)}")
        vals = []
        for col, k in zip(need, idx, strict=True):
            cell = row[k].strip()
            if cell == "" or cell.lower() == "nan":
                vals.append(math.nan)
                continue
            try:
                vals.append(float(cell))
            except ValueError:
                raise LogFormatError(f"{where}, column '{col}': not a number: {cell!r}") from None
        t_row = vals[0]
        if not math.isfinite(t_row):
            what = "empty" if row[idx[0]].strip() == "" else f"not a finite time: {row[idx[0]]!r}"
            raise LogFormatError(f"{where}, column 't_s': {what} (every sample needs its time)")
        if t_row < t_prev:
            raise LogFormatError(
                f"{where}, column 't_s': time goes backwards ({t_row!r} s after {t_prev!r} s "
                f"on line {line_prev})"
            )
        t_prev, line_prev = t_row, line_no
        rows.append(vals)
        lines.append(line_no)
    if not rows:
        raise LogFormatError(f"{source}: no data rows")
    data = np.array(rows)
    t = data[:, 0]
    a = data[:, 1 : 1 + (2 * n if joints else 3 * n)]
    b = data[:, 1 + a.shape[1] :].reshape(-1, n, 3)
    tensions = b if has_tension else tensions_from_motor_torques(robot, b)
    if joints:
        q = a.reshape(-1, n, 2)
    else:
        with np.errstate(invalid="ignore"):
            q = joints_from_motor_angles(robot, a.reshape(-1, n, 3), tensions)
    return EstimatorInput(t, q, tensions, np.array(lines, dtype=np.int64), tuple(need), data)


def describe_invalid(data: EstimatorInput, k: int, robot: Robot, source: str = "<log>") -> str:
    """Why sample ``k`` is invalid, naming its line and the cell: "LOG: line 7 (row 6),
    column 'tension_u2_c1_N': negative tension (-0.4 N)". "" if the sample is valid."""
    q, T = data.q[k], data.tensions[k]
    reason = check_sample(robot, q, T)
    if reason is None:
        return ""
    line = int(data.line[k]) if data.line is not None else k + 2
    where = f"{source}: line {line} (row {line - 1})"
    cols = data.columns or tuple(input_columns(robot.n_units))
    cells = data.cells[k] if data.cells is not None else np.full(len(cols), np.nan)
    joints = "alpha_u1_rad" in cols
    has_tension = "tension_u1_c1_N" in cols

    def tension_col(i: int, j: int) -> str:
        return f"tension_u{i}_c{j}_N" if has_tension else f"motor_torque_u{i}_c{j}_Nm"

    def beta_col(i: int) -> str:
        return f"beta_u{i}_rad" if joints else f"motor_angle_u{i}_c1…3_rad"

    if reason == "non-finite value":
        for col, v in zip(cols, cells, strict=True):
            if not math.isfinite(v):
                what = "empty or nan" if math.isnan(v) else f"not finite ({float(v)!r})"
                return f"{where}, column '{col}': {what}"
        i = int(np.flatnonzero(~np.all(np.isfinite(q), axis=1))[0]) + 1
        return f"{where}, column '{beta_col(i)}': no joint variables for these motor angles"
    if reason == "negative tension":
        i, j = (int(x) + 1 for x in np.argwhere(T < 0)[0])
        value = float(T[i - 1, j - 1])
        return f"{where}, column '{tension_col(i, j)}': negative tension ({value!r} N)"
    if reason == "bending angle beyond its limit":
        beta = q[:, 1]
        i = int(np.flatnonzero((beta < -1e-9) | (beta > robot.beta_max + 1e-9))[0]) + 1
        return (
            f"{where}, column '{beta_col(i)}': beta {math.degrees(beta[i - 1]):.3f} deg outside "
            f"[0, {math.degrees(robot.beta_max[i - 1]):.3f}] deg (the joint limit)"
        )
    return f"{where}: {reason}"  # pragma: no cover - check_sample's reasons are all above


def output_columns(n_units: int) -> list[str]:
    cols = ["t_s", "valid", "contact_unit"]
    cols += [f"torque_base_{a}_Nm" for a in "xyz"]
    cols += ["torque_local_x_Nm", "torque_local_y_Nm", "observable"]
    cols += [f"force_base_{a}_N" for a in "xyz"]
    cols += ["contact_s", "contact_s_std"]
    cols += [f"torque_origin_base_{a}_Nm" for a in "xyz"]
    for i in range(1, n_units + 1):
        cols += [f"dM_u{i}_x_Nm", f"dM_u{i}_y_Nm"]
    # "rod", "rod-fallback-linear" (a rod solve failed: the linear values), "linear",
    # or while tracking "rod-onset-linear" (a contact's first samples: the linear values)
    cols.append("model_status")
    return cols


def _fmt(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def format_output(est: BatchEstimate) -> str:
    n = est.dM.shape[1]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(output_columns(n))
    for k in range(est.t_s.shape[0]):
        obs = bool(est.observable[k])
        row: list[str] = [_fmt(est.t_s[k]), str(int(est.valid[k])), str(int(est.contact_unit[k]))]
        row += [_fmt(v) for v in est.torque_base[k]]
        row += [_fmt(v) for v in est.torque_local[k]]
        row.append(str(int(obs)))
        cells: Iterable[float] = (
            [*est.force_base[k], est.contact_s[k], est.contact_s_std[k], *est.torque_origin_base[k]]
            if math.isfinite(est.contact_s[k])  # the point solve's, observable or not
            else [math.nan] * 8
        )
        row += [_fmt(v) for v in cells]
        row += [_fmt(v) for v in est.dM[k].reshape(-1)]
        row.append("linear" if est.model_status is None else str(est.model_status[k]))
        w.writerow(row)
    return out.getvalue()
