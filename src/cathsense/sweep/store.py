"""Sweep results on disk: one CSV per finished chunk, written atomically, then merged.

Layout of an output directory::

    manifest.json         the sweep's fingerprint (a rerun into the directory must match)
    sweep.toml            the sweep file as given
    chunks/chunk_000012.csv   cases 12·chunk … of chunk 12, complete or absent
    results.csv           every case, sorted by case (written when all chunks exist)

A chunk file appears by rename after it is fully written and flushed, so a killed sweep
leaves only complete chunks behind; a rerun skips them and redoes only unfinished chunks.
Floats are written with ``repr`` (exact round trip); NaN as an empty field; booleans 0/1.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.robot.loader import robot_to_dict
from cathsense.sweep.case import columns
from cathsense.sweep.executor import chunk_bounds, n_chunks
from cathsense.sweep.spec import SweepSpec

TEXT_COLUMNS = {"status", "message", "kind", "hold", "observation", "baseline", "calibration_note"}


def fingerprint(spec: SweepSpec) -> str:
    """A hash of everything that determines the results (not the file's comments or path)."""
    parts: dict[str, Any] = {"robot": robot_to_dict(spec.robot)}
    for f in dataclasses.fields(spec):
        if f.name not in ("robot", "robot_ref", "source", "text"):
            parts[f.name] = repr(getattr(spec, f.name))
    blob = json.dumps(parts, sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _cell(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, float | np.floating):
        return "" if math.isnan(v) else repr(float(v))
    return str(v)


def _write_atomic(path: Path, header: list[str], rows: Iterable[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([_cell(row[c]) for c in header])
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class ResultStore:
    """The output directory of one sweep (see the module docstring)."""

    def __init__(self, out_dir: str | Path, spec: SweepSpec) -> None:
        self.dir = Path(out_dir)
        self.spec = spec
        self.columns = columns(spec.robot.n_units)
        self.chunks_dir = self.dir / "chunks"
        self.chunks_dir.mkdir(parents=True, exist_ok=True)
        manifest = self.dir / "manifest.json"
        fp = fingerprint(spec)
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text(encoding="utf-8")).get("fingerprint")
            except (ValueError, OSError) as exc:
                raise ValueError(f"{manifest}: unreadable manifest: {exc}") from None
            if old != fp:
                raise ValueError(
                    f"--out {self.dir}: holds results of a different sweep (fingerprint "
                    f"{old} ≠ {fp}); use another --out directory"
                )
        else:
            info = {"fingerprint": fp, "cases": spec.cases, "chunk": spec.chunk}
            manifest.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
            (self.dir / "sweep.toml").write_text(spec.text, encoding="utf-8")
        for tmp in self.chunks_dir.glob("*.tmp"):  # left by a killed writer
            tmp.unlink()

    def chunk_path(self, index: int) -> Path:
        return self.chunks_dir / f"chunk_{index:06d}.csv"

    def done(self) -> set[int]:
        """Indices of the chunks already on disk."""
        out = set()
        for i in range(n_chunks(self.spec)):
            if self.chunk_path(i).exists():
                out.add(i)
        return out

    def cases_done(self) -> int:
        return sum(len(range(*chunk_bounds(self.spec, i))) for i in self.done())

    def write(self, index: int, rows: list[dict[str, Any]]) -> None:
        first, stop = chunk_bounds(self.spec, index)
        if [r["case"] for r in rows] != list(range(first, stop)):
            raise ValueError(f"chunk {index}: rows do not cover cases {first}…{stop - 1}")
        _write_atomic(self.chunk_path(index), self.columns, rows)

    def merge(self) -> Path:
        """Write results.csv from every chunk (all must exist)."""
        missing = sorted(set(range(n_chunks(self.spec))) - self.done())
        if missing:
            raise ValueError(f"{self.dir}: {len(missing)} chunks unfinished (first {missing[0]})")
        out = self.dir / "results.csv"
        tmp = out.with_name("results.csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            fh.write(",".join(self.columns) + "\n")
            for i in range(n_chunks(self.spec)):
                with open(self.chunk_path(i), encoding="utf-8") as ch:
                    header = ch.readline().rstrip("\r\n")
                    if header != ",".join(self.columns):
                        raise ValueError(f"{self.chunk_path(i)}: unexpected columns")
                    fh.write(ch.read())
        os.replace(tmp, out)
        return out


def read_results(path: str | Path) -> dict[str, np.ndarray]:
    """results.csv as columns: text columns as str arrays, the rest float (NaN where empty)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        data: list[list[str]] = [[] for _ in header]
        for row in reader:
            for j, v in enumerate(row):
                data[j].append(v)
    out: dict[str, np.ndarray] = {}
    for name, vals in zip(header, data, strict=True):
        if name in TEXT_COLUMNS:
            out[name] = np.array(vals, dtype=object)
        else:
            out[name] = np.array([float(v) if v else math.nan for v in vals])
    return out
