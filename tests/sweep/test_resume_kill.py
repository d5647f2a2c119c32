"""A SIGKILLed sweep resumes without redoing or losing finished cases."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from cathsense.sweep.executor import SerialExecutor
from cathsense.sweep.runner import run_sweep
from cathsense.sweep.spec import load_sweep

# the linear observation ('cc', as tests/sweep/conftest.py): the resume is what is tested;
# 6 chunks of ~0.3-0.7 s each: after the second, seconds for the kill to land mid-sweep
SWEEP = (
    'robot = "article-3unit"\ncases = 30\nseed = 11\n'
    "[estimator]\nobservation = 'cc'\n[run]\nchunk = 5\n"
)


def _cli(args: list[str]) -> subprocess.Popen[str]:
    code = "import sys; from cathsense.cli.main import main; main(sys.argv[1:])"
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_sigkill_then_resume(tmp_path: Path) -> None:
    sweep = tmp_path / "kill.toml"
    sweep.write_text(SWEEP)
    out = tmp_path / "out"
    args = [
        "sweep", str(sweep), "--jobs", "1", "--out", str(out), "--no-progress", "--no-report",
    ]  # fmt: skip
    proc = _cli(args)
    chunks = out / "chunks"
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and len(list(chunks.glob("chunk_*.csv"))) < 2:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    finished = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in chunks.glob("*.csv")}
    assert 2 <= len(finished) < 6, "the kill must land mid-sweep"

    resumed = _cli(args)
    stdout, stderr = resumed.communicate(timeout=60)
    assert resumed.returncode == 0, stderr
    assert f"{5 * len(finished)} already done" in stdout
    for name, ident in finished.items():  # not redone: the very same files
        p = chunks / name
        assert (p.stat().st_ino, p.stat().st_mtime_ns) == ident
    # nothing lost and nothing changed: identical to an uninterrupted run
    ref = run_sweep(load_sweep(sweep), tmp_path / "ref", SerialExecutor(), progress=False)
    assert (out / "results.csv").read_bytes() == ref.results.read_bytes()
