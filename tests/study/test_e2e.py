"""A synthetic 4-subject study end to end through the CLI (runner, store, analysis)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from cathsense.cli.main import main
from cathsense.cli.study_cmd import builtin_study_text
from cathsense.study.store import read_records


def _one_scene_study(path: Path) -> Path:
    """The built-in study, 4 subjects, with only its first scene, pressed 6 mm deep, not 12
    (~12 N·mm at the start, half the steps to disengage), and no training trial (8 trials,
    not 32: the suite's time; every scene is run by the benchmark and by ``study
    simulate``; training trials through the runner: tests/study/test_runner.py)."""
    head, first, *_ = builtin_study_text(4, 5).split("[[scenes]]")
    head, n1 = re.subn(r"(?m)^training_trials = 1$", "training_trials = 0", head)
    first, n2 = re.subn(r"(?m)^depth_mm = 12\.0$", "depth_mm = 6.0", first)
    assert n1 == n2 == 1, "built-in study template changed"
    path.write_text(head + "[[scenes]]" + first, encoding="utf-8")
    return path


# 8 trials of ~500-800 steps in the runtime's quasi-static plant (~11 ms a step)
@pytest.mark.timeout(1800)
def test_synthetic_four_subject_study(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim"
    study = ["--study", str(_one_scene_study(tmp_path / "study.toml"))]
    main(["study", "simulate", "--subjects", "4", "--seed", "5", "--out", str(out), *study])
    recs = read_records(out / "records.jsonl")
    trials = [r for r in recs if r["kind"] == "trial"]
    assert len(trials) == 4 * 2 * (0 + 1)  # subjects × conditions × (training + recorded)
    assert not any(r["training"] for r in trials)
    firsts = [r["order"][0] for r in recs if r["kind"] == "stage_start" and r["stage"] == 1]
    assert sorted(firsts) == ["torque", "torque", "vibrotactile", "vibrotactile"]
    for r in trials:
        assert r["max_torque_truth_Nmm"] >= r["initial_torque_truth_Nmm"] > 0
        assert 0 < r["completion_time_s"] <= 120.0
        assert (out / r["log"]).is_file()
    # the simulated rest: each stage 2 starts ≥ 60 min after stage 1 ended (virtual clock)
    for sid in ("S01", "S02", "S03", "S04"):
        end1 = next(r for r in recs if r["kind"] == "stage_end" and r["subject"] == sid)
        start2 = next(
            r
            for r in recs
            if r["kind"] == "stage_start" and r["subject"] == sid and r["stage"] == 2
        )
        # (the clock's float sum: 259258.6 + 3600 − 259258.6 is 3600 less an ulp or so)
        assert start2["clock_s"] - end1["clock_s"] >= 3600.0 - 1e-6
        assert start2["clock"] == "virtual"
    res = json.loads((out / "analysis.json").read_text())
    assert res["n_subjects"] == 4
    assert (out / "report.md").is_file() and (out / "fig14.png").is_file()
    # rerunning resumes (nothing left to do) and appends no trial
    main(["study", "simulate", "--subjects", "4", "--seed", "5", "--out", str(out), *study])
    assert len([r for r in read_records(out / "records.jsonl") if r["kind"] == "trial"]) == 8
    assert "completion_time_s" in capsys.readouterr().out
