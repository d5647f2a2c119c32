"""A runner killed with SIGKILL mid-study keeps every completed trial and resumes."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from cathsense.study.store import read_records
from tests.study.conftest import small_text


def _cmd(study: Path, out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "cathsense",
        "study",
        "run",
        str(study),
        "--subject",
        "S01",
        "--out",
        str(out),
        "--yes",
        "--override-rest",
    ]


def test_sigkill_mid_study_then_resume(tmp_path: Path) -> None:
    study = tmp_path / "kill.toml"
    # 2 stages × 3 trials of ≤ 1.5 s (75 steps; they may end by timeout: the store is what
    # is tested): killed after 2 (mid stage 1), 4 left for the resume
    study.write_text(small_text(count=3, training=0, timeout_s=1.5), encoding="utf-8")
    out = tmp_path / "data"
    records = out / "records.jsonl"
    proc = subprocess.Popen(_cmd(study, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60.0
        n_trials = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if records.exists():
                n_trials = records.read_bytes().count(b'"kind":"trial"')
                if n_trials >= 2:
                    break
            time.sleep(0.01)
        assert proc.poll() is None, "runner finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    before = read_records(records)  # intact: every line complete and in sequence
    done = [r for r in before if r["kind"] == "trial"]
    assert len(done) >= 2
    for r in done:
        assert (out / r["log"]).is_file()
    res = subprocess.run(_cmd(study, out), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    after = read_records(records)
    assert after[: len(before)] == before  # nothing rewritten
    trials = [(r["stage"], r["trial"]) for r in after if r["kind"] == "trial"]
    assert sorted(trials) == [(s, k) for s in (1, 2) for k in range(3)]
    assert len(set(trials)) == len(trials)
    assert [r["kind"] for r in after].count("stage_end") == 2
    assert json.loads(records.read_text().splitlines()[-1])["kind"] == "stage_end"


def _in_process(cmd: list[str]) -> tuple[int, str]:
    """``cmd`` (from :func:`_cmd`) through the same entry point in this process (the
    process itself is what test_sigkill_mid_study_then_resume runs): exit code, stderr."""
    from cathsense.cli.main import main

    err = io.StringIO()
    code = 0
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            main(cmd[3:])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    return code, err.getvalue()


def test_partial_last_line_stops_run_until_repaired(tmp_path: Path) -> None:
    study = tmp_path / "p.toml"
    # short trials (they end by timeout): the store's records are what is tested
    study.write_text(small_text(count=1, training=0, timeout_s=0.5), encoding="utf-8")
    out = tmp_path / "data"
    cmd = _cmd(study, out)
    assert _in_process(cmd)[0] == 0
    records = out / "records.jsonl"
    data = records.read_bytes()
    records.write_bytes(data[:-5])
    code, err = _in_process(cmd)
    assert code == 2 and "partial last record" in err
    assert "Traceback" not in err
    assert records.read_bytes() == data[:-5]  # reported, not silently changed
    code, err = _in_process([*cmd, "--repair-partial"])
    assert code == 0, err
    kinds = [r["kind"] for r in read_records(records)]
    assert "repair" in kinds and kinds[-1] == "stage_end"
