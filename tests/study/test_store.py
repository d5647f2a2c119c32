"""Crash-safe records: round trip, partial/corrupt line detection, explicit repair."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from cathsense.study.store import (
    StoreCorruptError,
    StudyStore,
    quarantine_partial_last,
    read_records,
)


def _store(tmp_path: Path, n: int) -> StudyStore:
    st = StudyStore(tmp_path)
    text = "name = 'x'\n"
    st.init(text, hashlib.sha256(text.encode()).hexdigest())
    for k in range(n):
        st.append("trial", {"subject": "S01", "trial": k, "value": k * 1.5})
    return st


def test_round_trip_and_sequence(tmp_path: Path) -> None:
    _store(tmp_path, 3)
    recs = read_records(tmp_path / "records.jsonl")
    assert [r["seq"] for r in recs] == [0, 1, 2]
    assert [r["value"] for r in recs] == [0.0, 1.5, 3.0]
    # a fresh store on the same folder sees the same records and continues the sequence
    st = StudyStore(tmp_path)
    assert st.append("stage_end", {"subject": "S01"})["seq"] == 3


def test_partial_last_line_is_detected_not_dropped(tmp_path: Path) -> None:
    st = _store(tmp_path, 3)
    data = st.path.read_bytes()
    st.path.write_bytes(data[:-7])  # killed mid-write of the last record
    with pytest.raises(StoreCorruptError) as exc:
        read_records(st.path)
    assert exc.value.partial_last and exc.value.line == 3
    assert f"{st.path}:3: partial last record" in str(exc.value)


def test_complete_but_unterminated_last_line_is_still_reported(tmp_path: Path) -> None:
    st = _store(tmp_path, 2)
    st.path.write_bytes(st.path.read_bytes()[:-1])  # valid JSON, newline missing
    with pytest.raises(StoreCorruptError, match=":2: partial last record"):
        read_records(st.path)


def test_corrupt_middle_line_is_not_repairable(tmp_path: Path) -> None:
    st = _store(tmp_path, 3)
    lines = st.path.read_bytes().split(b"\n")
    lines[1] = lines[1][:10] + b"#" + lines[1][11:]
    st.path.write_bytes(b"\n".join(lines))
    with pytest.raises(StoreCorruptError) as exc:
        read_records(st.path)
    assert not exc.value.partial_last and exc.value.line == 2
    with pytest.raises(StoreCorruptError):
        quarantine_partial_last(st.path)


def test_missing_line_breaks_the_sequence(tmp_path: Path) -> None:
    st = _store(tmp_path, 3)
    lines = st.path.read_bytes().split(b"\n")
    st.path.write_bytes(b"\n".join([lines[0], lines[2], b""]))
    with pytest.raises(StoreCorruptError, match="seq 2, expected 1"):
        read_records(st.path)


def test_quarantine_moves_the_partial_line_and_records_it(tmp_path: Path) -> None:
    st = _store(tmp_path, 3)
    full = st.path.read_bytes()
    st.path.write_bytes(full[:-7])
    side = quarantine_partial_last(st.path)
    recs = read_records(st.path)
    assert [r["kind"] for r in recs] == ["trial", "trial", "repair"]
    assert recs[-1]["moved_to"] == side.name and recs[-1]["line"] == 3
    last_line = full.rstrip(b"\n").split(b"\n")[-1]
    assert side.read_bytes() == last_line[:-6]


def test_non_finite_values_are_refused(tmp_path: Path) -> None:
    st = _store(tmp_path, 0)
    with pytest.raises(ValueError, match="trial record"):
        st.append("trial", {"value": float("nan")})
    assert not st.path.exists() or read_records(st.path) == []


def test_other_definition_in_same_folder_is_refused(tmp_path: Path) -> None:
    _store(tmp_path, 1)
    StudyStore(tmp_path).init("name = 'x'\n", hashlib.sha256(b"name = 'x'\n").hexdigest())
    with pytest.raises(ValueError, match="different study definition"):
        StudyStore(tmp_path).init("name = 'y'\n", hashlib.sha256(b"name = 'y'\n").hexdigest())


def test_lines_are_plain_json(tmp_path: Path) -> None:
    st = _store(tmp_path, 2)
    for raw in st.path.read_text().splitlines():
        assert json.loads(raw)["kind"] == "trial"
