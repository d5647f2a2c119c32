"""Imported by the local executor's forkserver: loads the numba kernels once, so every
forked worker starts warm (the first case of a cold process costs ≈ 1 s)."""

from __future__ import annotations

import contextlib

from cathsense.sweep.case import run_case
from cathsense.sweep.spec import parse_sweep

# only an optimisation: a real failure shows up in the sweep's own cases
with contextlib.suppress(Exception):
    run_case(parse_sweep('robot = "article-3unit"\ncases = 1\n'), 0)
