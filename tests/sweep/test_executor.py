"""Executor equivalence: in-process, local processes and a Dask LocalCluster agree bit for bit."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from cathsense.sweep.executor import (
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
)
from cathsense.sweep.runner import run_sweep
from tests.sweep.conftest import small_spec

HAS_DASK = importlib.util.find_spec("distributed") is not None


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(
        small_spec(cases=16), out, SerialExecutor(), progress=False
    ).results.read_bytes()


def test_local_processes_match_serial(reference: bytes, tmp_path: Path) -> None:
    ex = ProcessExecutor(2)
    try:
        run = run_sweep(small_spec(cases=16), tmp_path, ex, progress=False)
    finally:
        ex.close()
    assert run.workers == 2
    assert run.results.read_bytes() == reference


@pytest.mark.skipif(not HAS_DASK, reason="dask[distributed] not installed (extra 'dask')")
def test_dask_local_cluster_matches_serial(reference: bytes, tmp_path: Path) -> None:
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        ex = DaskExecutor(cluster.scheduler_address)
        try:
            run = run_sweep(small_spec(cases=16), tmp_path, ex, progress=False)
        finally:
            ex.close()
    assert run.workers == 2
    assert run.results.read_bytes() == reference


def test_executor_choice_and_bad_arguments() -> None:
    assert isinstance(make_executor(1), SerialExecutor)
    assert isinstance(make_executor(2), ProcessExecutor)
    with pytest.raises(ValueError, match="--jobs"):
        make_executor(0)
    with pytest.raises(ValueError, match="one, not both"):
        make_executor(2, "tcp://127.0.0.1:1")


def test_missing_dask_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "dask", None)
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(RuntimeError, match=r"cathsense\[dask\]"):
        DaskExecutor("tcp://127.0.0.1:8786")


@pytest.mark.skipif(not HAS_DASK, reason="dask[distributed] not installed (extra 'dask')")
def test_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(RuntimeError, match="cannot connect"):
        DaskExecutor("tcp://127.0.0.1:9", timeout_s=1.0)
