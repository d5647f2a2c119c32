"""Crash-safe study data: one append-only JSON Lines file per study folder.

Layout of a study folder::

    DIR/study.toml        copy of the definition the data were taken with (sha256 checked)
    DIR/records.jsonl     one JSON object per line, appended and fsync'd one at a time
    DIR/logs/*.mcap       one per-trial log (written, fsync'd, then its record appended);
                          folders from before the MCAP switch hold ``*.jsonl`` logs

Every record has ``kind`` (``stage_start``, ``trial``, ``stage_end``, ``tlx``,
``rest_override``, ``repair``), ``seq`` (0, 1, 2 … in file order) and ``written_utc``.
A record is written with a single ``write`` of the whole line on an O_APPEND file
followed by ``fsync``, so a killed session loses at most the record being written,
which is then a partial last line. Reading checks every line: a line that is not
complete JSON, lacks its newline or breaks the ``seq`` order raises
:class:`StoreCorruptError` naming file and line. Nothing is dropped or kept
silently: :func:`quarantine_partial_last` (``cathsense study run --repair-partial``)
moves a partial *last* line to a side file and records that it did.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from cathsense.errors import CathsenseError

RECORDS = "records.jsonl"
DEFINITION = "study.toml"
LOGS = "logs"
KINDS = ("stage_start", "trial", "stage_end", "tlx", "rest_override", "repair")


class StoreCorruptError(CathsenseError, ValueError):
    """The records file has a corrupt or partial line; the message names file and line."""

    def __init__(self, message: str, line: int, partial_last: bool) -> None:
        super().__init__(message)
        self.line = line
        self.partial_last = partial_last


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_durable(path: Path, data: bytes) -> None:
    """Write ``data`` to a new file atomically (temp + fsync + rename + dir fsync)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def read_records(path: Path) -> list[dict[str, Any]]:
    """All records of ``path`` (missing file = none); raises StoreCorruptError."""
    if not path.exists():
        return []
    data = path.read_bytes()
    out: list[dict[str, Any]] = []
    lines = data.split(b"\n")
    # data ending in "\n" leaves one empty string after the last line
    complete, tail = lines[:-1], lines[-1]
    n_lines = len(complete) + (1 if tail else 0)
    for n, raw in enumerate([*complete, *([tail] if tail else [])], start=1):
        last = n == n_lines
        unterminated = last and bool(tail)
        try:
            rec = json.loads(raw.decode("utf-8"))
            ok = isinstance(rec, dict) and rec.get("kind") in KINDS
        except (UnicodeDecodeError, json.JSONDecodeError):
            ok = False
            rec = None
        if not ok or unterminated:
            what = "partial last record (session killed mid-write?)" if last else "corrupt record"
            hint = (
                "; inspect it, then rerun with --repair-partial to move it to a side file"
                if last
                else "; the file needs manual repair (nothing was changed)"
            )
            raise StoreCorruptError(f"{path}:{n}: {what}{hint}", n, partial_last=last)
        assert isinstance(rec, dict)
        if rec.get("seq") != len(out):
            raise StoreCorruptError(
                f"{path}:{n}: record seq {rec.get('seq')!r}, expected {len(out)} "
                "(lines missing or reordered); the file needs manual repair",
                n,
                partial_last=False,
            )
        out.append(rec)
    return out


def quarantine_partial_last(path: Path) -> Path:
    """Move a partial last line of ``path`` into ``path.partial-<utc>`` and record it.

    Refuses (StoreCorruptError) if the damage is not confined to the last line.
    """
    try:
        read_records(path)
    except StoreCorruptError as exc:
        if not exc.partial_last:
            raise
        data = path.read_bytes()
        cut = data.rstrip(b"\n").rfind(b"\n") + 1
        stamp = utc_now().replace(":", "").replace("-", "")
        side = path.with_name(f"{path.name}.partial-{stamp}")
        write_durable(side, data[cut:])
        with open(path, "r+b") as fh:
            fh.truncate(cut)
            fh.flush()
            os.fsync(fh.fileno())
        store = StudyStore(path.parent)
        store.append(
            "repair",
            {"action": "quarantined partial last line", "line": exc.line, "moved_to": side.name},
        )
        return side
    raise ValueError(f"{path}: no partial last line to repair")


class StudyStore:
    """The records of one study folder. Use :meth:`append` for every record."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / RECORDS
        self.logs = self.folder / LOGS
        self._records: list[dict[str, Any]] | None = None

    def init(self, definition_text: str, sha256: str) -> None:
        """Create the folder (or check it matches): the definition copy must be identical."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self.logs.mkdir(exist_ok=True)
        copy = self.folder / DEFINITION
        if copy.exists():
            import hashlib

            have = hashlib.sha256(copy.read_bytes()).hexdigest()
            if have != sha256:
                raise ValueError(
                    f"{self.folder}: holds data of a different study definition "
                    f"({copy} differs from the given file); use another --out folder"
                )
        else:
            write_durable(copy, definition_text.encode("utf-8"))

    def records(self) -> list[dict[str, Any]]:
        if self._records is None:
            self._records = read_records(self.path)
        return list(self._records)

    def append(self, kind: str, fields: dict[str, Any]) -> dict[str, Any]:
        """Append one record durably; returns it (with kind, seq, written_utc)."""
        if kind not in KINDS:
            raise ValueError(f"record kind {kind!r} not one of {KINDS}")
        existing = self.records()
        rec = {"kind": kind, "seq": len(existing), "written_utc": utc_now(), **fields}
        try:  # JSON has no NaN: refusing it keeps every record readable by any parser
            text = json.dumps(rec, separators=(",", ":"), allow_nan=False)
        except ValueError as exc:
            raise ValueError(f"{kind} record: {exc}") from None
        line = (text + "\n").encode("utf-8")
        new = not self.path.exists()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            view = memoryview(line)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
        if new:
            _fsync_dir(self.folder)
        assert self._records is not None
        self._records.append(rec)
        return rec

    def of(self, kind: str, **match: Any) -> list[dict[str, Any]]:
        return [
            r
            for r in self.records()
            if r["kind"] == kind and all(r.get(k) == v for k, v in match.items())
        ]


LOG_FORMATS = ("mcap", "jsonl")


def set_aside(path: Path) -> Path | None:
    """Move a leftover log (a trial that never got its record: the session died) to
    ``*.aborted-N`` (the first free N) so it is kept, never overwritten; returns where."""
    if not path.exists():
        return None
    k = 1
    while path.with_name(f"{path.name}.aborted-{k}").exists():
        k += 1
    side = path.with_name(f"{path.name}.aborted-{k}")
    os.replace(path, side)
    return side


def fsync_path(path: Path) -> None:
    """fsync a written file and its directory entry (a log closed by someone else)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    _fsync_dir(path.parent)


@contextmanager
def trial_log(path: Path) -> Iterator[Any]:
    """A per-trial JSON Lines log, fsync'd on close (the format before the MCAP switch;
    kept for tools that still write it). A leftover log is set aside as ``*.aborted-N``."""
    set_aside(path)
    with open(path, "w", encoding="utf-8") as fh:
        yield fh
        fh.flush()
        os.fsync(fh.fileno())
    _fsync_dir(path.parent)


@contextmanager
def trial_recorder(path: Path, **recorder_options: Any) -> Iterator[Any]:
    """A per-trial MCAP log (:class:`cathsense.io.recording.Recorder`), closed (summary
    written) and fsync'd on exit, also when the trial raises. A leftover log is set aside
    as ``*.aborted-N``; a log cut by a kill is readable up to its last flushed chunk
    (``LogReader.truncated`` says where it ends). ``recorder_options`` go to Recorder."""
    from cathsense.io.recording import Recorder

    set_aside(path)
    rec = Recorder(path, **recorder_options)
    try:
        yield rec
    finally:
        rec.close()
        fsync_path(path)


def log_path(folder: Path, record: dict[str, Any]) -> Path | None:
    """The trial log a record names (relative to the study folder), or None."""
    name = record.get("log")
    return None if not name else Path(folder) / str(name)


def check_trial_log(folder: Path, record: dict[str, Any]) -> str | None:
    """Why a trial record's log is not intact (missing, unknown format, sha256 differs),
    or None. Works for both formats (``log_format`` "mcap", or "jsonl" in old folders)."""
    path = log_path(folder, record)
    if path is None:
        return "the record names no log"
    fmt = record.get("log_format", "jsonl")
    if fmt not in LOG_FORMATS:
        return f"{path}: unknown log_format {fmt!r} (known: {', '.join(LOG_FORMATS)})"
    if not path.is_file():
        return f"{path}: missing"
    want = record.get("log_sha256")
    if want is not None:
        import hashlib

        have = hashlib.sha256(path.read_bytes()).hexdigest()
        if have != want:
            return f"{path}: sha256 {have[:12]}… differs from the record's {str(want)[:12]}…"
    return None


def read_trial_log(folder: Path, record: dict[str, Any]) -> Iterator[tuple[str, float, dict]]:
    """The messages of a trial's log as (topic, t_s, payload), whatever its format.

    MCAP logs yield their channels (``/truth``, ``/estimate``, …). Old JSON Lines logs
    (one object per step) yield each line on the topic ``/step``.
    """
    path = log_path(folder, record)
    if path is None:
        raise ValueError("trial record: no 'log' field")
    fmt = record.get("log_format", "jsonl")
    if fmt == "mcap":
        from cathsense.io.recording import LogReader

        yield from LogReader(path).messages()
    elif fmt == "jsonl":
        with open(path, encoding="utf-8") as fh:
            for n, line in enumerate(fh, start=1):
                if not line.strip():
                    continue
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    raise ValueError(f"{path}:{n}: corrupt log line") from None
                yield "/step", float(entry.get("t_s", 0.0)), entry
    else:
        raise ValueError(f"{path}: unknown log_format {fmt!r} (known: {', '.join(LOG_FORMATS)})")
