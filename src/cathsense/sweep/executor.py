"""One executor interface for sweeps: in-process, local processes, or a Dask cluster.

An executor runs ``run_chunk(spec, index)`` for a list of chunk indices and yields
``(index, rows)`` as chunks finish, in any order. Results do not depend on the executor
(every case is seeded by its own index), so the choice is only about speed.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

from cathsense.sweep.case import run_cases
from cathsense.sweep.spec import SweepSpec

Rows = list[dict[str, Any]]


def chunk_bounds(spec: SweepSpec, index: int) -> tuple[int, int]:
    """Cases [first, stop) of chunk ``index``."""
    first = index * spec.chunk
    return first, min(first + spec.chunk, spec.cases)


def n_chunks(spec: SweepSpec) -> int:
    return -(-spec.cases // spec.chunk)


def run_chunk(spec: SweepSpec, index: int) -> tuple[int, Rows]:
    """The task every executor runs (a module-level function, so it pickles)."""
    first, stop = chunk_bounds(spec, index)
    return index, run_cases(spec, first, stop)


class Executor(Protocol):
    """Runs chunks; ``workers`` is the parallelism, for reports."""

    workers: int

    def run(self, spec: SweepSpec, chunks: Sequence[int]) -> Iterator[tuple[int, Rows]]: ...

    def close(self) -> None: ...


class SerialExecutor:
    """In this process, one chunk after another (``--jobs 1``; also the tests' reference)."""

    workers = 1

    def run(self, spec: SweepSpec, chunks: Sequence[int]) -> Iterator[tuple[int, Rows]]:
        for i in chunks:
            yield run_chunk(spec, i)

    def close(self) -> None:
        pass


# Single-threaded BLAS in the workers: the matrices are ≤ 30×30, where OpenBLAS threads only
# contend for the cores the other workers need (measured 1.33× → 1.81× at 2 workers).
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class ProcessExecutor:
    """Local worker processes (concurrent.futures).

    Workers fork from a forkserver that started with single-threaded BLAS and loaded the
    numba kernels once (:mod:`cathsense.sweep._warm`); plain spawn where there is none.
    """

    def __init__(self, jobs: int) -> None:
        if jobs < 1:
            raise ValueError(f"--jobs: must be >= 1 (got {jobs})")
        self.workers = jobs
        self._pool: cf.ProcessPoolExecutor | None = None

    def run(self, spec: SweepSpec, chunks: Sequence[int]) -> Iterator[tuple[int, Rows]]:
        if self._pool is None:
            for var in BLAS_ENV:  # inherited by the forkserver / spawned workers
                os.environ.setdefault(var, "1")
            ctx: mp.context.BaseContext
            if "forkserver" in mp.get_all_start_methods():
                fs = mp.get_context("forkserver")
                fs.set_forkserver_preload(["cathsense.sweep._warm"])
                ctx = fs
            else:
                ctx = mp.get_context("spawn")
            self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        futures = [self._pool.submit(run_chunk, spec, i) for i in chunks]
        try:
            for fut in cf.as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor:
    """A Dask distributed cluster at ``address`` (tcp://HOST:8786); needs the ``dask`` extra.

    Every worker must be able to import cathsense (same version) and read the robot: the
    spec travels with the tasks, so robot files need not exist on the workers.
    """

    def __init__(self, address: str, timeout_s: float = 10.0) -> None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise RuntimeError(
                "--scheduler needs Dask: pip install 'cathsense[dask]' (dask[distributed])"
            ) from None
        try:
            self._client = Client(address, timeout=f"{timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(f"--scheduler {address}: cannot connect: {exc}") from None
        self.workers = max(1, sum(self._client.nthreads().values()))

    def run(self, spec: SweepSpec, chunks: Sequence[int]) -> Iterator[tuple[int, Rows]]:
        from dask.distributed import as_completed

        spec_f = self._client.scatter(spec, broadcast=True)
        futures = [
            self._client.submit(run_chunk, spec_f, i, key=f"sweep-chunk-{i}-{id(spec)}", pure=False)
            for i in chunks
        ]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        self._client.close()


def make_executor(jobs: int | None = None, scheduler: str | None = None) -> Executor:
    """``--scheduler`` → Dask; else ``--jobs`` local processes (1 = in this process)."""
    if scheduler is not None:
        if jobs is not None:
            raise ValueError("--jobs and --scheduler: give one, not both")
        return DaskExecutor(scheduler)
    jobs = mp.cpu_count() if jobs is None else jobs
    if jobs < 1:
        raise ValueError(f"--jobs: must be >= 1 (got {jobs})")
    return SerialExecutor() if jobs == 1 else ProcessExecutor(jobs)
