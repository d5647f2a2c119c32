"""A figure of a quantity that is not observable is reported as not scored, never as passed."""

from __future__ import annotations

from typing import Any

from cathsense.reproduce.report import render_report
from cathsense.reproduce.runner import score


def _d_force(torque_pct: float = 0.27) -> dict[str, Any]:
    return {
        "max_error_pct": {"1": 80.02, "2": torque_pct, "3": 0.2},
        "torque_error_pct": torque_pct,
        "point_error_pct_of_length": 0.08,
        "force_error_pct": 0.25,
        "identified_pct": 100.0,
        "distal_unchanged": True,
        "by_model": {},
    }


def test_d_force_unit_1_is_not_scored() -> None:
    r = score("D-force", _d_force())
    assert r["scored"] == {"1": False, "2": True, "3": True}
    assert "not observable" in r["not_scored"]
    assert r["passed"] is True  # on units 2 and 3 only
    assert score("D-force", _d_force(torque_pct=3.5))["passed"] is False
    assert score("A", {"max_error_pct": 0.5})["scored"] is True


def test_c_force_is_not_scored() -> None:
    r = score("C-force", {"max_error_pct": 83.3, "finding": {}})
    assert r["scored"] is False and r["passed"] is None and "not observable" in r["not_scored"]


def test_report_marks_not_scored_figures() -> None:
    results = {
        "A": score("A", {"max_error_pct": 0.46}),
        "C-force": score("C-force", {"max_error_pct": 83.3, "finding": {}}),
        "D-force": score("D-force", _d_force()),
    }
    report = render_report(results, 1.0)
    rows = {line.split("|")[1].strip(): line for line in report.splitlines() if line[:2] == "| "}
    assert "u1: 80.02 (not scored) / u2: 0.27 / u3: 0.20" in rows["D-force"]
    assert rows["D-force"].endswith("| yes (u1 not scored) |")
    assert "83.30 (not scored)" in rows["C-force"] and rows["C-force"].endswith("| not scored |")
    assert "(not scored)" not in rows["A"] and rows["A"].endswith("| yes |")
    assert "*not scored*" in report
