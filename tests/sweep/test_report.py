"""The report: ranking finds a planted sensitivity; binning and identification are consistent."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.sweep.case import columns
from cathsense.sweep.executor import SerialExecutor
from cathsense.sweep.report import analyse, binned, spearman, write_report
from cathsense.sweep.runner import run_sweep
from tests.sweep.conftest import small_spec


def _synthetic(n: int, seed: int) -> dict[str, np.ndarray]:
    """Results where the torque error grows with the length error only."""
    rng = np.random.default_rng(seed)
    res: dict[str, np.ndarray] = {}
    for c in columns(3):
        res[c] = rng.uniform(-0.05, 0.05, n)
    res["status"] = np.array(["ok"] * n, dtype=object)
    res["message"] = np.array([""] * n, dtype=object)
    res["hold"] = np.array(["cables"] * n, dtype=object)
    res["observation"] = np.array(["cc"] * n, dtype=object)
    res["mu"] = np.zeros(n)
    res["mu_applied"] = np.zeros(n)
    res["unit_true"] = rng.integers(1, 4, n).astype(float)
    res["unit_ok"] = (rng.uniform(size=n) < 0.9).astype(float)
    res["observable"] = (res["unit_true"] >= 2).astype(float)
    res["torque_true_Nmm"] = rng.uniform(5, 60, n)
    L = np.sqrt(np.mean(np.stack([res[f"dL_rel_{i}"] for i in (1, 2, 3)]) ** 2, axis=0))
    res["torque_err_rel"] = 10 * L + rng.uniform(0, 0.02, n)
    return res


def test_planted_sensitivity_ranks_first() -> None:
    rep = analyse(_synthetic(400, 0))
    errors = [e for e in rep.sensitivity if e["group"] == "error"]
    assert errors[0]["factor"] == "|length error| rms"
    assert errors[0]["rho_torque_err_rel"] > 0.9
    assert all(
        abs(e["rho_torque_err_rel"]) < 0.3
        for e in errors[1:]
        if math.isfinite(e["rho_torque_err_rel"])
    )
    mu = next(e for e in rep.sensitivity if e["factor"].startswith("friction"))
    assert math.isnan(mu["rho_torque_err_rel"])  # constant factor: undefined, not 0


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.integers(1, 200), st.integers(0, 2**31))
def test_bins_cover_every_finite_pair_once(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.choice([rng.uniform(size=n), np.round(rng.uniform(size=n), 1)])
    y = rng.uniform(size=n)
    y[rng.uniform(size=n) < 0.2] = np.nan
    b = binned(x, y)
    assert sum(e["count"] for e in b) == int(np.isfinite(y).sum())
    assert all(e["x_lo"] <= e["x_mid"] <= e["x_hi"] for e in b)


def test_failures_are_counted_by_kind_and_settings_reported() -> None:
    res = _synthetic(10, 1)
    res["status"][:3] = "sim_failed"
    res["message"][:3] = [
        "joints solve did not converge: residual 2.49e+00 after 7 iterations",
        "joints solve did not converge: residual 0.937 after 8 iterations",
        "cable-length hold: |Δuv| = 3e-05 rad left",
    ]
    s = analyse(res).summary
    assert (s["hold"], s["observation"], s["sim_failed"]) == ("cables", "cc", 3)
    assert s["failures"] == {
        "joints solve did not converge: residual # after # iterations": 2,
        "cable-length hold: |Δuv| = # rad left": 1,
    }
    # results written before the columns existed: the end-disk hold was the only one
    del res["hold"], res["observation"]
    s = analyse(res).summary
    assert (s["hold"], s["observation"]) == ("end-disk", "not recorded")


def test_spearman_is_rank_based_and_nan_safe() -> None:
    x = np.linspace(0, 1, 20)
    assert spearman(x, np.exp(10 * x)) == 1.0
    assert spearman(x, -(x**3)) == -1.0
    assert math.isnan(spearman(np.zeros(20), x))
    assert math.isnan(spearman(x[:2], x[:2]))


def test_report_files_from_a_real_sweep(tmp_path: Path) -> None:
    spec = small_spec(
        cases=16, extra="[reference]\nhold = 'end-disk'\n[estimator]\nobservation = 'cc'\n"
    )
    run = run_sweep(spec, tmp_path, SerialExecutor(), progress=False)
    rep = write_report(run.results, tmp_path, title="t")
    for f in ("report.md", "report.json", *rep.figures):
        assert (tmp_path / f).stat().st_size > 0
    assert len(rep.figures) == 4
    md = (tmp_path / "report.md").read_text()
    # friction acts now (mu_applied), so the report does not disclaim it; it scores targets
    assert "not applied" not in md and "Sensitivity ranking" in md
    assert "## Targets" in md and "false contact" in md
    assert "reference hold: **end-disk**" in md and "observation model: **cc**" in md
    blob = json.loads((tmp_path / "report.json").read_text())
    s = blob["summary"]
    assert s["ok"] + s["sim_failed"] == 16
    assert sum(s["failures"].values()) == s["sim_failed"]
    assert (s["hold"], s["observation"]) == ("end-disk", "cc")
    idents = [b["mean"] * b["count"] for b in blob["identification_vs_torque"]]
    # over the contact cases (contact-free ones have no torque): their "right" rate
    det = s["detection"]
    assert sum(b["count"] for b in blob["identification_vs_torque"]) == det["contact_cases"]
    assert math.isclose(sum(idents) / det["contact_cases"], det["right"])
    free = det["free_cases"]
    assert det["contact_cases"] + free == s["ok"]
    n_right = det["right"] * det["contact_cases"] + (1 - det["false_contact"]) * free
    assert math.isclose(n_right / s["ok"], s["identification_rate"])
