"""Sweep throughput: cases/s at 1 and 2 local workers and on a 2-worker Dask LocalCluster.

    .venv/bin/python benchmarks/bench_sweep.py [--cases 600] [--rod-cases 100] [--full]

Each executor first runs a small warm-up sweep (numba kernels loaded, pools started), then
the timed sweep of the 3-unit robot. Timed: the default sweep file (the reference holds the
cables, constant-curvature observation) with --cases cases at 1 and 2 local workers and on
Dask; ``observation = "rod"`` with --rod-cases cases at 1 and 2 local workers; and, for
comparison, the end-disk hold (the sweep's default before the cable hold) at 2 workers.
--realistic times docs/realistic.toml's settings (calibrated baseline, friction, 20 ms
held contacts, rod observation; --realistic-cases cases, 2 workers) and the same with
``observation = "cc"``, and with ``baseline = "model"`` (the uncertainty-aware test); and
the realistic sweep in this process with single-threaded BLAS (as in the workers), as CPU
time a case: the machine's other load barely changes it, so 2 / (CPU s a case) is what 2
idle cores would give.
--full also times the issue's target: 10 000 default cases on 2 local workers (≤ 10 min,
≥ 17 cases/s). Figures are measured in this one run; the machine's other load shows in them.
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from cathsense.sweep.executor import DaskExecutor, Executor, ProcessExecutor, SerialExecutor
from cathsense.sweep.runner import run_sweep
from cathsense.sweep.spec import parse_sweep

TARGET = 10_000 / 600  # cases/s for 10 000 cases in 10 minutes
ROD = "[estimator]\nobservation = 'rod'\n"
END_DISK = "[reference]\nhold = 'end-disk'\n"
REALISTIC = Path(__file__).parents[1] / "docs" / "realistic.toml"


def realistic_text(cases: int, seed: int, chunk: int, observation: str, baseline: str) -> str:
    """docs/realistic.toml with cases, seed, chunk, observation and baseline replaced."""
    import re

    text = REALISTIC.read_text(encoding="utf-8")
    for key, val in (("cases", cases), ("seed", seed), ("chunk", chunk)):
        text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {val}", text)
    text = re.sub(r"(?m)^observation = .*$", f'observation = "{observation}"', text)
    return re.sub(r"(?m)^baseline = .*$", f'baseline = "{baseline}"', text)


def timed_realistic(cases: int, root: Path, observation: str, baseline: str) -> float:
    """cases/s of the realistic sweep on 2 local workers (after a small warm-up sweep)."""
    ex = ProcessExecutor(2)
    label = f"realistic, {baseline}, {observation}: 2 workers"
    try:
        warm = parse_sweep(realistic_text(8, 99, 4, observation, baseline))
        run_sweep(warm, root / f"{label}-warm", ex, progress=False)
        t0 = time.perf_counter()
        spec = parse_sweep(realistic_text(cases, 1, 20, observation, baseline))
        run = run_sweep(spec, root / label, ex, progress=False)
        dt = time.perf_counter() - t0
    finally:
        ex.close()
    rate = run.computed / dt
    print(f"{label:44s} {run.computed:6d} cases {dt:8.1f} s {rate:7.1f} cases/s", flush=True)
    return rate


def cpu_realistic(cases: int, root: Path) -> float:
    """CPU seconds a case of docs/realistic.toml's settings, in this process (serial)."""
    ex = SerialExecutor()
    run_sweep(parse_sweep(realistic_text(4, 99, 4, "rod", "calibrated")), root / "cpu-warm", ex,
              progress=False)  # fmt: skip
    spec = parse_sweep(realistic_text(cases, 1, 20, "rod", "calibrated"))
    t0 = time.process_time()
    run = run_sweep(spec, root / "cpu", ex, progress=False)
    per_case = (time.process_time() - t0) / run.computed
    print(f"{'realistic, calibrated, rod: CPU a case':44s} {run.computed:6d} cases "
          f"{1e3 * per_case:8.1f} ms -> {2.0 / per_case:6.1f} cases/s on 2 idle cores",
          flush=True)  # fmt: skip
    return per_case


def spec_text(cases: int, seed: int, chunk: int = 50, extra: str = "") -> str:
    head = f'robot = "article-3unit"\ncases = {cases}\nseed = {seed}\n'
    return f"{head}{extra}[run]\nchunk = {chunk}\n"


def timed(
    make: Callable[[], Executor],
    cases: int,
    root: Path,
    label: str,
    extra: str = "",
    chunk: int = 50,
) -> float:
    ex = make()
    try:
        warm = parse_sweep(spec_text(max(4 * ex.workers, cases // 6), 99, 4, extra))
        run_sweep(warm, root / f"{label}-warm", ex, progress=False)
        t0 = time.perf_counter()
        spec = parse_sweep(spec_text(cases, 1, chunk, extra))
        run = run_sweep(spec, root / label, ex, progress=False)
        dt = time.perf_counter() - t0
    finally:
        ex.close()
    rate = run.computed / dt
    print(f"{label:36s} {run.computed:6d} cases {dt:8.1f} s {rate:7.1f} cases/s", flush=True)
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=600)
    ap.add_argument("--rod-cases", type=int, default=100)
    ap.add_argument("--full", action="store_true", help="also 10 000 cases on 2 local workers")
    ap.add_argument("--realistic", action="store_true", help="only docs/realistic.toml's sweeps")
    ap.add_argument("--realistic-cases", type=int, default=200)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.realistic:
            n = args.realistic_cases
            rates = [
                timed_realistic(n, root, "rod", "calibrated"),
                timed_realistic(n, root, "cc", "calibrated"),
                timed_realistic(n, root, "cc", "model"),
            ]
            print(f"target: >= {TARGET:.1f} cases/s; " + ", ".join(
                f"{r / TARGET:.2f}x" for r in rates) + " of it")  # fmt: skip
            # in-process, BLAS single-threaded as in the workers (set before its first call)
            from threadpoolctl import threadpool_limits

            with threadpool_limits(limits=1):
                per_case = cpu_realistic(n, root)
            print(f"CPU-bound: {2.0 / per_case / TARGET:.2f}x the target on 2 idle cores")
            return
        r1 = timed(lambda: ProcessExecutor(1), args.cases, root, "cables, cc: local, 1 worker")
        r2 = timed(lambda: ProcessExecutor(2), args.cases, root, "cables, cc: local, 2 workers")
        print(f"local scaling 2/1 workers: {r2 / r1:.2f}x")
        if importlib.util.find_spec("distributed") is not None:
            from dask.distributed import LocalCluster

            with LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster:
                rd = timed(
                    lambda: DaskExecutor(cluster.scheduler_address),
                    args.cases,
                    root,
                    "cables, cc: dask LocalCluster, 2 w.",
                )
            print(f"dask / local at 2 workers: {rd / r2:.2f}x")
        else:
            print("dask LocalCluster: skipped (dask[distributed] not installed)")
        n = args.rod_cases
        rr1 = timed(lambda: ProcessExecutor(1), n, root, "cables, rod: local, 1 worker", ROD, 10)
        rr2 = timed(lambda: ProcessExecutor(2), n, root, "cables, rod: local, 2 workers", ROD, 10)
        print(f"rod local scaling 2/1 workers: {rr2 / rr1:.2f}x")
        re2 = timed(
            lambda: ProcessExecutor(2), args.cases, root, "end-disk, cc: local, 2 workers", END_DISK
        )
        print(f"cable hold / end-disk hold at 2 workers: {r2 / re2:.2f}x")
        print(
            f"target (default sweep): >= {TARGET:.1f} cases/s; 10 000 cases at 2 local "
            f"workers ≈ {10_000 / r2 / 60:.1f} min (projected)"
        )
        if args.full:
            t0 = time.perf_counter()
            run = run_sweep(parse_sweep(spec_text(10_000, 2, 100)), root / "full",
                            ProcessExecutor(2), progress=False)  # fmt: skip
            dt = time.perf_counter() - t0
            verdict = "meets" if dt <= 600 else "misses"
            print(
                f"full: {run.computed} cases in {dt / 60:.2f} min = {run.computed / dt:.1f} "
                f"cases/s ({verdict} the 10-minute target)"
            )


if __name__ == "__main__":
    main()
