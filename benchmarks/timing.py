"""The benchmarks' one timing helper (imported by the bench_*.py scripts)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_s(fn: Callable[[], object], n: int) -> float:
    """Median wall time (s) of ``n`` calls of ``fn``, after one warm-up call."""
    fn()
    ts = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        fn()
        ts[k] = time.perf_counter() - t0
    return float(np.median(ts))
