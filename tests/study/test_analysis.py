"""Analysis against hand-computed statistics on a small fixed data set (scipy as reference)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from cathsense.study.analysis import dz_confidence, load_data, paired_test, run_analysis
from cathsense.study.store import StudyStore
from tests.tolerances import SOLVER

# per subject: (order, [torque trials], [vibrotactile trials]) for completion time
TIMES = {
    "S01": ("TV", [60.0, 70.0], [40.0, 44.0]),
    "S02": ("VT", [82.0, 78.0], [50.0, 46.0]),
    "S03": ("TV", [55.0, 65.0], [45.0, 35.0]),
    "S04": ("VT", [90.0, 100.0], [52.0, 48.0]),
    "S05": ("TV", [70.0, 72.0], [38.0, 42.0]),
    "S06": ("VT", [66.0, 64.0], [41.0, 39.0]),
}


def _write(folder: Path) -> None:
    st = StudyStore(folder)
    st.init("x", hashlib.sha256(b"x").hexdigest())
    for sid, (order, tt, vv) in TIMES.items():
        conds = ["torque", "vibrotactile"] if order == "TV" else ["vibrotactile", "torque"]
        for stage, cond in enumerate(conds, start=1):
            st.append(
                "stage_start", {"subject": sid, "stage": stage, "condition": cond, "order": conds}
            )
            vals = tt if cond == "torque" else vv
            # a training trial with an absurd value must not enter the analysis
            for k, v in enumerate([999.0, *vals]):
                st.append(
                    "trial",
                    {
                        "subject": sid,
                        "stage": stage,
                        "condition": cond,
                        "trial": k,
                        "training": k == 0,
                        "completion_time_s": v,
                        "max_torque_truth_Nmm": 2.0 * v,
                        "max_torque_est_Nmm": v,
                        "free_at_end": True,
                        "ended_by": "end",
                    },
                )


def test_statistics_match_hand_computation(tmp_path: Path) -> None:
    _write(tmp_path)
    res = run_analysis(tmp_path)
    a = np.array([np.mean(t[1]) for t in TIMES.values()])
    b = np.array([np.mean(t[2]) for t in TIMES.values()])
    m = res["metrics"]["completion_time_s"]
    n = len(a)
    mean = sum(a) / n
    sd = math.sqrt(sum((x - mean) ** 2 for x in a) / (n - 1))
    assert math.isclose(m["torque"]["mean"], mean, rel_tol=SOLVER)
    assert math.isclose(m["torque"]["sd"], sd, rel_tol=SOLVER)
    srt = sorted(b)  # n = 6: median = mean of 3rd and 4th; linear q25 at rank 1.25
    assert math.isclose(m["vibrotactile"]["median"], (srt[2] + srt[3]) / 2, rel_tol=SOLVER)
    q25 = srt[1] + 0.25 * (srt[2] - srt[1])
    q75 = srt[3] + 0.75 * (srt[4] - srt[3])
    assert math.isclose(m["vibrotactile"]["iqr"], q75 - q25, rel_tol=SOLVER)
    d = a - b
    pt = m["paired"]
    assert math.isclose(pt["shapiro_p"], stats.shapiro(d).pvalue, rel_tol=SOLVER)
    assert pt["test"] == "paired t"  # these differences are compatible with normality
    t_hand = d.mean() / (d.std(ddof=1) / math.sqrt(n))
    assert math.isclose(pt["statistic"], t_hand, rel_tol=SOLVER)
    assert math.isclose(pt["p"], stats.ttest_rel(a, b).pvalue, rel_tol=SOLVER)
    assert math.isclose(pt["dz"], d.mean() / d.std(ddof=1), rel_tol=SOLVER)
    # torque metric is 2 × time: identical test statistic, d_z scale-free
    assert math.isclose(
        res["metrics"]["max_torque_truth_Nmm"]["paired"]["dz"], pt["dz"], rel_tol=SOLVER
    )
    # order effects: period = first − second stage
    first = np.array([np.mean(t[1] if t[0] == "TV" else t[2]) for t in TIMES.values()])
    second = np.array([np.mean(t[2] if t[0] == "TV" else t[1]) for t in TIMES.values()])
    per = m["order"]["period"]
    assert math.isclose(per["p"], stats.ttest_rel(first, second).pvalue, rel_tol=SOLVER)
    g1 = [d[k] for k, t in enumerate(TIMES.values()) if t[0] == "TV"]
    g2 = [d[k] for k, t in enumerate(TIMES.values()) if t[0] == "VT"]
    tbs = m["order"]["treatment_by_sequence"]
    assert math.isclose(tbs["p"], stats.ttest_ind(g1, g2, equal_var=False).pvalue, rel_tol=SOLVER)
    assert (tmp_path / "fig14.png").stat().st_size > 1000
    report = (tmp_path / "report.md").read_text()
    assert "75.58 ± 26.36" in report and f"{mean:.2f} ± {sd:.2f}" in report
    assert json.loads((tmp_path / "analysis.json").read_text())["n_subjects"] == 6


def test_non_normal_differences_use_wilcoxon() -> None:
    a = np.array([10.0, 11.0, 10.5, 10.2, 10.8, 30.0, 10.1, 10.4])
    b = np.zeros_like(a) + 9.0
    assert stats.shapiro(a - b).pvalue < 0.05
    pt = paired_test(a, b)
    assert pt["test"] == "Wilcoxon signed-rank"
    ref = stats.wilcoxon(a, b)
    assert pt["statistic"] == ref.statistic and math.isclose(pt["p"], ref.pvalue, rel_tol=SOLVER)


@pytest.mark.parametrize("dz, n", [(0.8, 6), (-1.3, 12), (0.0, 24), (4.0, 4)])
def test_dz_interval_inverts_the_noncentral_t(dz: float, n: int) -> None:
    lo, hi = dz_confidence(dz, n)
    t = dz * math.sqrt(n)
    assert lo < dz < hi
    assert math.isclose(stats.nct.cdf(t, n - 1, lo * math.sqrt(n)), 0.975, abs_tol=1e-8)
    assert math.isclose(stats.nct.cdf(t, n - 1, hi * math.sqrt(n)), 0.025, abs_tol=1e-8)


def test_training_trials_are_excluded(tmp_path: Path) -> None:
    _write(tmp_path)
    data = load_data(tmp_path)
    assert all(not r["training"] for r in data.trials)
    assert data.values["completion_time_s"]["torque"]["S01"] == 65.0
