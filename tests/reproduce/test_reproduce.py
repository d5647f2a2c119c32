"""`cathsense reproduce`: the contract of results.json, the report and the figures."""

import json
import subprocess
import sys

import pytest

from cathsense.reproduce.runner import score, select
from tests.cli_run import run_in_process

_in_process = run_in_process  # (test_reproduce_c_and_d_meet_their_targets: a process)


def test_select_groups_and_rejects_unknown():
    assert select("A,C") == ["A", "C-moment", "C-force"]
    assert select("D-force") == ["D-force"]
    with pytest.raises(ValueError, match="unknown check 'Z'"):
        select("A,Z")


def test_score_marks_failures():
    assert score("A", {"max_error_pct": 0.5})["passed"] is True
    assert score("A", {"max_error_pct": 1.5})["passed"] is False
    r = score(
        "D-moment",
        {
            "max_error_pct": {"1": 1.0, "2": 1.0, "3": 2.5},
            "identified_pct": 100.0,
            "distal_unchanged": True,
        },
    )
    assert r["passed"] is False and r["article_pct"]["3"] == 4.76


def test_reproduce_cli_writes_results_report_and_figures(tmp_path):
    out = tmp_path / "rep"
    res = _in_process("reproduce", "--checks", "A,B,E", "--out", str(out), "--jobs", "1")
    assert res.returncode == 0, res.stderr
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {"A", "B", "E"}
    for key, r in results.items():
        assert {"max_error_pct", "target_pct", "article_pct", "passed", "cases"} <= set(r), key
        assert r["cases"]
    # the fast model and the rod agree in free space far inside the article's 2 %
    assert results["A"]["max_error_pct"] < 1.0
    assert all(len(c["reference_N"]) == 3 for c in results["B"]["cases"])
    report = (out / "report.md").read_text()
    assert "| A |" in report and "| E |" in report
    for name in ("A_force_vs_beta.png", "B_force_vs_alpha.png", "E_bench.png"):
        assert (out / name).stat().st_size > 1000


def test_reproduce_cli_bad_check_is_one_line(tmp_path):
    res = _in_process("reproduce", "--checks", "Q", "--out", str(tmp_path))
    assert res.returncode != 0 and "unknown check" in res.stderr and "Traceback" not in res.stderr


def test_reproduce_c_and_d_meet_their_targets(tmp_path):
    """The headline claims: C and D scored on the rod model, with the cables held."""
    out = tmp_path / "cd"
    res = subprocess.run(
        [sys.executable, "-m", "cathsense.cli.main", "reproduce", "--checks", "C,D",
         "--out", str(out), "--jobs", "2"],
        capture_output=True,
        text=True,
        timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {"C-moment", "C-force", "D-moment", "D-force"}
    for key in ("C-moment", "D-moment", "D-force"):
        assert results[key]["passed"] is True, (key, results[key]["max_error_pct"])
        assert results[key]["hold"] == "cables" and results[key]["model"] == "rod"
    assert results["D-moment"]["identified_pct"] == 100.0
    assert results["D-force"]["identified_pct"] == 100.0
    assert results["D-moment"]["distal_unchanged"] and results["D-force"]["distal_unchanged"]
    # the non-twisting linear model really is worse on the same data (the test can fail)
    assert results["C-moment"]["by_model"]["cc-mean_error_pct"] > 5.0
    assert results["C-force"]["observable"] is False
    report = (out / "report.md").read_text()
    assert "**The hold.**" in report and "| D-force |" in report
