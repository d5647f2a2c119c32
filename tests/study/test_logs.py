"""Per-trial MCAP logs: every signal of a simulated trial, crash safety, old JSONL folders."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from cathsense.io.recording import LogReader
from cathsense.robot import load_robot
from cathsense.study.analysis import run_analysis
from cathsense.study.definition import parse_study
from cathsense.study.operator import OperatorParams, SimulatedOperator
from cathsense.study.runner import LOG_FORMAT, run_subject
from cathsense.study.store import StudyStore, check_trial_log, read_trial_log, trial_recorder
from tests.study.conftest import small_text
from tests.tolerances import EXACT

ROBOT = load_robot("article-3unit")


class Exp:
    name = "test"

    def info(self, message: str) -> None:
        pass

    def confirm(self, message: str) -> bool:
        return True

    def tlx(self, subject: str, condition: str) -> dict[str, float] | None:
        return None


def test_simulated_trial_log_holds_every_signal(tmp_path: Path) -> None:
    text = small_text()
    st = parse_study(text, str(tmp_path / "s.toml"), lambda _: 3)
    store = StudyStore(tmp_path / "data")
    store.init(text, st.sha256)
    op = SimulatedOperator(OperatorParams(), "S01")
    run_subject(st, ROBOT, store, "S01", op, Exp(), override_rest=True)
    trials = {r["condition"]: r for r in store.of("trial")}
    assert set(trials) == {"torque", "vibrotactile"}
    for cond, rec in trials.items():
        assert rec["log_format"] == LOG_FORMAT == "mcap" and rec["log"].endswith(".mcap")
        assert check_trial_log(store.folder, rec) is None
        log = LogReader(store.folder / rec["log"])
        assert log.truncated is None
        n = rec["steps"]
        counts = {t: c.message_count for t, c in log.channels.items()}
        for topic in ("/robot/setpoint", "/robot/tensions", "/estimate", "/truth"):
            assert counts[topic] == n, topic
        assert counts["/operator/action"] == n and counts["/master/input"] == n - 1
        fb = "/glove/command" if cond == "vibrotactile" else "/master/feedback"
        other = "/master/feedback" if cond == "vibrotactile" else "/glove/command"
        assert counts[fb] == n and counts[other] == 0
        assert log.settings()["subject"] == "S01" and log.settings()["condition"] == cond
        truth = [m for _, _, m in log.messages(["/truth"])]
        peak = max(m["max_torque_Nm"] for m in truth) * 1e3
        assert abs(peak - rec["max_torque_truth_Nmm"]) <= EXACT * max(1.0, peak)
        assert truth[0]["in_contact"] and truth[-1]["in_contact"] != rec["free_at_end"]
        events = [m["event"] for _, _, m in log.messages(["/trial/event"])]
        assert events == ["start", rec["ended_by"]]
        assert log.robot() is not None


_KILLED_WRITER = """
import os, signal, sys
from pathlib import Path
from cathsense.study.store import trial_recorder
with trial_recorder(Path(sys.argv[1]), threaded=False, flush_period_s=1e9) as rec:
    for k in range(200):
        rec.tensions(k * 0.01, [[1.0, 2.0, 3.0]] * 3)
    rec.flush()
    for k in range(200, 400):  # never flushed: lost with the process
        rec.tensions(k * 0.01, [[1.0, 2.0, 3.0]] * 3)
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_killed_trial_log_is_set_aside_and_readable_to_its_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "S01_stage1_trial000.mcap"
    res = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(path)], timeout=60)
    assert res.returncode == -9
    with trial_recorder(path, threaded=False) as rec:  # the trial is run again
        rec.tensions(0.0, np.ones((3, 3)))
    aborted = tmp_path / "S01_stage1_trial000.mcap.aborted-1"
    assert aborted.is_file() and path.is_file()
    log = LogReader(aborted)
    assert log.truncated is not None and "ends early" in log.truncated
    assert len(list(log.messages(["/robot/tensions"]))) == 200
    assert LogReader(path).truncated is None


def test_old_jsonl_log_records_still_analyse(tmp_path: Path) -> None:
    """A folder written before the MCAP switch: JSONL logs named by the records."""
    st = StudyStore(tmp_path)
    st.init("x", hashlib.sha256(b"x").hexdigest())
    vals = {"S01": (60.0, 40.0), "S02": (80.0, 50.0), "S03": (70.0, 45.0)}
    for sid, (tq, vib) in vals.items():
        for stage, (cond, v) in enumerate((("torque", tq), ("vibrotactile", vib)), start=1):
            st.append("stage_start", {"subject": sid, "stage": stage, "condition": cond,
                                      "order": ["torque", "vibrotactile"]})  # fmt: skip
            name = f"logs/{sid}_stage{stage}_trial000.jsonl"
            lines = [{"t_s": 0.0, "in_contact": True}, {"t_s": 0.02, "in_contact": False}]
            data = "".join(json.dumps(x) + "\n" for x in lines).encode()
            (tmp_path / name).write_bytes(data)
            st.append(
                "trial",
                {
                    "subject": sid,
                    "stage": stage,
                    "condition": cond,
                    "trial": 0,
                    "training": False,
                    "completion_time_s": v,
                    "max_torque_truth_Nmm": v,
                    "max_torque_est_Nmm": v,
                    "free_at_end": True,
                    "ended_by": "end",
                    "log": name,
                    "log_format": "jsonl",
                    "log_sha256": hashlib.sha256(data).hexdigest(),
                },
            )
    (tmp_path / "logs" / "S03_stage2_trial000.jsonl").write_bytes(b"{}\n")  # tampered
    res = run_analysis(tmp_path)
    assert res["n_subjects"] == 3
    assert res["logs"]["formats"] == {"mcap": 0, "jsonl": 6, "none": 0}
    (problem,) = res["logs"]["problems"]
    assert "S03 stage 2" in problem and "sha256" in problem
    assert "problems: 1" in (tmp_path / "report.md").read_text()
    rec = next(r for r in st.of("trial", subject="S01", stage=1))
    steps = list(read_trial_log(tmp_path, rec))
    assert [(t, m["in_contact"]) for _, t, m in steps] == [(0.0, True), (0.02, False)]
