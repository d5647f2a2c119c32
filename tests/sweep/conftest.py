"""Shared helpers of the sweep tests: small sweep files."""

from __future__ import annotations

from cathsense.sweep.spec import SweepSpec, parse_sweep

MINIMAL = 'robot = "article-3unit"\ncases = 12\nseed = 7\n'


def small_spec(cases: int = 12, chunk: int = 4, seed: int = 7, extra: str = "") -> SweepSpec:
    head = f'robot = "article-3unit"\ncases = {cases}\nseed = {seed}\n'
    if "[estimator]" not in extra:  # the linear observation keeps the suite fast
        extra += "\n[estimator]\nobservation = 'cc'\n"
    text = f"{head}{extra}\n[run]\nchunk = {chunk}\n"
    return parse_sweep(text, source="small.toml")
