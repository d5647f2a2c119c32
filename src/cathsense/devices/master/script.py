"""The ``script`` master: replays a timed trajectory file (tests and headless runs).

File format (CSV, UTF-8; lines starting with ``#`` are comments; a header row first)::

    # cathsense master script
    t_s,mode,unit,alpha_deg,beta_deg,x_mm,y_mm,z_mm,clutch,estop
    0.0,joint,3,0,0,,,,1,0
    2.0,joint,3,0,30,,,,1,0
    4.0,task,3,,,10,0,110,1,0

Columns:

- ``t_s`` (required): script time, s, ≥ 0 and strictly increasing.
- ``mode`` (required): ``joint`` or ``task``.
- ``unit`` (required): the selected unit, 1-based (1 = base) as in PHYSICS.md.
- joint rows: ``alpha_deg`` and ``beta_deg`` (or ``alpha_rad`` and ``beta_rad``; one pair
  per file), β ≥ 0.
- task rows: ``x_mm``, ``y_mm``, ``z_mm`` (or ``x_m``, ``y_m``, ``z_m``), the tip target in
  frame {0}.
- ``clutch`` (optional, default 1) and ``estop`` (optional, default 0): 0/1/true/false.

Cells a row's mode does not use may be empty. Between two consecutive rows with the same
mode and unit the target is interpolated linearly (in α, β as written, or in x, y, z);
otherwise — and for ``clutch``/``estop`` — the earlier row holds until the next row's
time. Before the first row the first row holds; after the last row the last row holds
(``finished`` becomes True). Errors name the file, the line and the column.
"""

from __future__ import annotations

import bisect
import csv
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cathsense.devices.master.base import MasterDevice, MasterInput, Mode
from cathsense.errors import CathsenseError


class ScriptError(CathsenseError, ValueError):
    """A malformed script file; the message names file, line and column."""


@dataclass(frozen=True)
class ScriptRow:
    t_s: float
    mode: Mode
    unit: int  # 0-based
    joint: tuple[float, float] | None  # (α, β) rad
    tip_m: tuple[float, float, float] | None
    clutch: bool
    estop: bool
    line: int


_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def parse_script(
    text: str, source: str = "<script>", n_units: int | None = None
) -> list[ScriptRow]:
    """Parse and validate script ``text`` (see the module docstring)."""
    lines = [(n, ln) for n, ln in enumerate(text.splitlines(), start=1)]
    body = [(n, ln) for n, ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise ScriptError(f"{source}: empty script (no header row)")
    header_line, header_text = body[0]
    header = [h.strip() for h in next(csv.reader([header_text]))]
    where = f"{source}:{header_line}"
    dup = {h for h in header if header.count(h) > 1}
    if dup:
        raise ScriptError(f"{where}: duplicate column(s) {', '.join(sorted(dup))}")
    for req in ("t_s", "mode", "unit"):
        if req not in header:
            raise ScriptError(f"{where}: missing required column '{req}'")

    ang_deg = ("alpha_deg", "beta_deg")
    ang_rad = ("alpha_rad", "beta_rad")
    pos_mm = ("x_mm", "y_mm", "z_mm")
    pos_m = ("x_m", "y_m", "z_m")
    known = {"t_s", "mode", "unit", "clutch", "estop", *ang_deg, *ang_rad, *pos_mm, *pos_m}
    unknown = [h for h in header if h not in known]
    if unknown:
        raise ScriptError(f"{where}: unknown column(s) {', '.join(unknown)}")
    ang: tuple[tuple[str, ...], float] | None = None
    if any(c in header for c in ang_deg) and any(c in header for c in ang_rad):
        raise ScriptError(f"{where}: give angles in deg or rad columns, not both")
    for cols, scale in ((ang_deg, math.pi / 180.0), (ang_rad, 1.0)):
        if any(c in header for c in cols):
            miss = [c for c in cols if c not in header]
            if miss:
                raise ScriptError(f"{where}: missing column '{miss[0]}'")
            ang = (cols, scale)
    pos: tuple[tuple[str, ...], float] | None = None
    if any(c in header for c in pos_mm) and any(c in header for c in pos_m):
        raise ScriptError(f"{where}: give positions in mm or m columns, not both")
    for pcols, scale in ((pos_mm, 1e-3), (pos_m, 1.0)):
        if any(c in header for c in pcols):
            miss = [c for c in pcols if c not in header]
            if miss:
                raise ScriptError(f"{where}: missing column '{miss[0]}'")
            pos = (pcols, scale)

    rows: list[ScriptRow] = []
    for line_no, line in body[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        at = f"{source}:{line_no}"
        if len(cells) != len(header):
            raise ScriptError(f"{at}: {len(cells)} cells, header has {len(header)}")
        rec = dict(zip(header, cells, strict=True))

        def num(col: str, rec: dict[str, str] = rec, at: str = at) -> float:
            cell = rec[col]
            if cell == "":
                raise ScriptError(f"{at}: column '{col}' is empty")
            try:
                v = float(cell)
            except ValueError:
                raise ScriptError(f"{at}: column '{col}': {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise ScriptError(f"{at}: column '{col}': {cell!r} is not finite")
            return v

        def flag(col: str, default: bool, rec: dict[str, str] = rec, at: str = at) -> bool:
            cell = rec.get(col, "").lower()
            if cell == "":
                return default
            if cell in _TRUE:
                return True
            if cell in _FALSE:
                return False
            raise ScriptError(f"{at}: column '{col}': {rec[col]!r} is not 0/1/true/false")

        t = num("t_s")
        if t < 0:
            raise ScriptError(f"{at}: column 't_s': must be ≥ 0, got {t}")
        if rows and t <= rows[-1].t_s:
            raise ScriptError(
                f"{at}: column 't_s': {t} does not increase (previous {rows[-1].t_s})"
            )
        mode = rec["mode"].lower()
        if mode not in ("joint", "task"):
            raise ScriptError(f"{at}: column 'mode': expected joint or task, got {rec['mode']!r}")
        u = num("unit")
        if u != int(u) or u < 1 or (n_units is not None and u > n_units):
            rng = f"1…{n_units}" if n_units is not None else "≥ 1"
            raise ScriptError(
                f"{at}: column 'unit': expected an integer {rng}, got {rec['unit']!r}"
            )
        joint: tuple[float, float] | None = None
        tip: tuple[float, float, float] | None = None
        if mode == "joint":
            if ang is None:
                raise ScriptError(f"{at}: joint row but no alpha/beta columns")
            (ca, cb), s = ang
            joint = (num(ca) * s, num(cb) * s)
            if joint[1] < 0:
                raise ScriptError(f"{at}: column '{cb}': beta must be ≥ 0")
        else:
            if pos is None:
                raise ScriptError(f"{at}: task row but no x/y/z columns")
            xyz, s = pos
            tip = (num(xyz[0]) * s, num(xyz[1]) * s, num(xyz[2]) * s)
        rows.append(
            ScriptRow(
                t_s=t,
                mode=mode,  # type: ignore[arg-type]
                unit=int(u) - 1,
                joint=joint,
                tip_m=tip,
                clutch=flag("clutch", True),
                estop=flag("estop", False),
                line=line_no,
            )
        )
    if not rows:
        raise ScriptError(f"{source}: no data rows after the header")
    return rows


def load_script(path: str | Path, n_units: int | None = None) -> list[ScriptRow]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScriptError(f"{p}: cannot read: {exc}") from None
    return parse_script(text, source=str(p), n_units=n_units)


def sample_script(rows: list[ScriptRow], t_s: float) -> MasterInput:
    """The command at script time ``t_s`` (pure; MasterInput.t_s = ``t_s``)."""
    times = [r.t_s for r in rows]
    k = bisect.bisect_right(times, t_s) - 1
    if k < 0:
        r = rows[0]
        return _input(r, t_s, r.joint, r.tip_m)
    r = rows[k]
    if k + 1 < len(rows):
        nxt = rows[k + 1]
        if nxt.mode == r.mode and nxt.unit == r.unit:
            w = (t_s - r.t_s) / (nxt.t_s - r.t_s)
            if r.joint is not None and nxt.joint is not None:
                a = r.joint[0] + w * (nxt.joint[0] - r.joint[0])
                b = r.joint[1] + w * (nxt.joint[1] - r.joint[1])
                return _input(r, t_s, (a, b), None)
            if r.tip_m is not None and nxt.tip_m is not None:
                p = np.asarray(r.tip_m) + w * (np.asarray(nxt.tip_m) - np.asarray(r.tip_m))
                return _input(r, t_s, None, (float(p[0]), float(p[1]), float(p[2])))
    return _input(r, t_s, r.joint, r.tip_m)


def _input(
    r: ScriptRow,
    t_s: float,
    joint: tuple[float, float] | None,
    tip: tuple[float, float, float] | None,
) -> MasterInput:
    return MasterInput(
        t_s=t_s,
        mode=r.mode,
        selected_unit=r.unit,
        joint_target=joint,
        tip_target_m=None if tip is None else np.asarray(tip, dtype=float),
        clutch=r.clutch,
        estop=r.estop,
    )


class ScriptMaster(MasterDevice):
    """Replays a script file in real time from ``open()`` (or from construction).

    path: the script file; n_units: checks the unit column when given.
    clock: monotonic time in s; ``read().t_s`` is this clock's time.
    """

    interface = "script"

    def __init__(
        self,
        path: str | Path,
        n_units: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rows = load_script(path, n_units)
        self._clock = clock
        self._t0: float | None = None

    @property
    def duration_s(self) -> float:
        return self.rows[-1].t_s

    def open(self) -> None:
        if self._t0 is None:
            self._t0 = self._clock()

    def elapsed_s(self) -> float:
        self.open()
        assert self._t0 is not None
        return self._clock() - self._t0

    @property
    def finished(self) -> bool:
        return self._t0 is not None and self.elapsed_s() >= self.duration_s

    def read(self) -> MasterInput:
        now = self._clock()
        self.open()
        assert self._t0 is not None
        s = sample_script(self.rows, now - self._t0)
        return MasterInput(
            t_s=now,
            mode=s.mode,
            selected_unit=s.selected_unit,
            joint_target=s.joint_target,
            tip_target_m=s.tip_target_m,
            clutch=s.clutch,
            estop=s.estop,
        )
