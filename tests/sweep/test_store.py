"""Resumable storage: chunks skip on rerun, exact CSV round trip, a different sweep refused."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cathsense.sweep.case import run_cases
from cathsense.sweep.executor import SerialExecutor, n_chunks, run_chunk
from cathsense.sweep.runner import run_sweep
from cathsense.sweep.store import ResultStore, read_results
from tests.sweep.conftest import small_spec


class CountingExecutor(SerialExecutor):
    def __init__(self) -> None:
        self.seen: list[int] = []

    def run(self, spec, chunks):  # type: ignore[no-untyped-def]
        for i in chunks:
            self.seen.append(i)
            yield run_chunk(spec, i)


def test_rerun_skips_finished_chunks_and_keeps_their_files(tmp_path: Path) -> None:
    spec = small_spec(cases=10, chunk=4)
    store = ResultStore(tmp_path, spec)
    store.write(1, run_cases(spec, 4, 8))
    before = store.chunk_path(1).stat()
    ex = CountingExecutor()
    run = run_sweep(spec, tmp_path, ex, progress=False)
    assert ex.seen == [0, 2] and n_chunks(spec) == 3
    assert (run.skipped, run.computed) == (4, 6)
    after = store.chunk_path(1).stat()
    assert (before.st_ino, before.st_mtime_ns) == (after.st_ino, after.st_mtime_ns)
    ex2 = CountingExecutor()
    again = run_sweep(spec, tmp_path, ex2, progress=False)
    assert ex2.seen == [] and again.computed == 0
    assert list(read_results(again.results)["case"]) == list(range(10))


def test_csv_round_trip_is_exact(tmp_path: Path) -> None:
    spec = small_spec(cases=4, chunk=4)
    rows = run_cases(spec, 0, 4)
    store = ResultStore(tmp_path, spec)
    store.write(0, rows)
    res = read_results(store.merge())
    for k, row in enumerate(rows):
        for col, v in row.items():
            got = res[col][k]
            if isinstance(v, str):
                assert got == v
            elif isinstance(v, float) and math.isnan(v):
                assert math.isnan(got)
            else:
                assert got == float(v), col  # repr() round-trips every float exactly


def test_a_different_sweep_in_the_same_directory_is_refused(tmp_path: Path) -> None:
    ResultStore(tmp_path, small_spec(seed=1))
    ResultStore(tmp_path, small_spec(seed=1))  # same sweep: fine
    with pytest.raises(ValueError, match="different sweep"):
        ResultStore(tmp_path, small_spec(seed=2))
    with pytest.raises(ValueError, match="different sweep"):  # the hold changes every result
        ResultStore(tmp_path, small_spec(seed=1, extra="[reference]\nhold = 'end-disk'\n"))


def test_partial_writes_are_discarded_and_rows_must_match_the_chunk(tmp_path: Path) -> None:
    spec = small_spec(cases=8, chunk=4)
    store = ResultStore(tmp_path, spec)
    (store.chunks_dir / "chunk_000000.csv.tmp").write_text("case,sta")  # a killed writer
    store = ResultStore(tmp_path, spec)
    assert store.done() == set() and not list(store.chunks_dir.glob("*.tmp"))
    with pytest.raises(ValueError, match="chunk 1"):
        store.write(1, run_cases(spec, 0, 4))
    with pytest.raises(ValueError, match="unfinished"):
        store.merge()
