"""Run a sweep: the unfinished chunks through an executor into a result store."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from cathsense.sweep.executor import Executor, n_chunks
from cathsense.sweep.spec import SweepSpec
from cathsense.sweep.store import ResultStore


@dataclass(frozen=True)
class SweepRun:
    """What one invocation did: cases found done, cases computed now, wall time (s)."""

    results: Path
    cases: int
    skipped: int
    computed: int
    seconds: float
    workers: int

    @property
    def cases_per_s(self) -> float:
        return self.computed / self.seconds if self.seconds > 0 else float("nan")


def run_sweep(
    spec: SweepSpec, out_dir: str | Path, executor: Executor, progress: bool = True
) -> SweepRun:
    """Compute every chunk not yet in ``out_dir``, then merge results.csv."""
    store = ResultStore(out_dir, spec)
    done = store.done()
    pending = [i for i in range(n_chunks(spec)) if i not in done]
    skipped = store.cases_done()
    computed = 0
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.cases, initial=skipped, unit="case", smoothing=0.1)
    try:
        if pending:
            for index, rows in executor.run(spec, pending):
                store.write(index, rows)
                computed += len(rows)
                if bar is not None:
                    bar.update(len(rows))
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    return SweepRun(store.merge(), spec.cases, skipped, computed, seconds, executor.workers)
