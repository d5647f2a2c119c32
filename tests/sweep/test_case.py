"""One case: deterministic in (seed, k), perturbs the right fields, scores the estimator."""

from __future__ import annotations

import math

import numpy as np

from cathsense.robot import load_robot
from cathsense.sweep.case import columns, perturbed_robot, run_case, run_cases
from tests.sweep.conftest import small_spec
from tests.tolerances import SIM_REL

NO_ERRORS = (
    "[model_error]\nyoungs_modulus_rel = 0.0\nhole_radius_rel = 0.0\nlength_rel = 0.0\n"
    "[noise]\ntension_N = 0.0\n"
)


def _same(a: dict, b: dict) -> bool:
    return all(
        (isinstance(a[c], float) and math.isnan(a[c]) and math.isnan(b[c])) or a[c] == b[c]
        for c in a
    )


def test_same_seed_same_rows_in_any_order() -> None:
    spec = small_spec(cases=6)
    forward = run_cases(spec, 0, 6)
    backward = [run_case(spec, k) for k in reversed(range(6))][::-1]
    assert all(_same(a, b) for a, b in zip(forward, backward, strict=True))
    assert list(forward[0]) == columns(3)
    other = run_cases(small_spec(cases=6, seed=8), 0, 6)
    assert not any(a["dE_rel_1"] == b["dE_rel_1"] for a, b in zip(forward, other, strict=True))


def test_perturbed_robot_scales_only_the_swept_fields() -> None:
    robot = load_robot("article-3unit")
    d = np.array([0.1, -0.2, 0.05])
    true = perturbed_robot(robot, d, -d, 2 * d)
    for u, t, di in zip(robot.units, true.units, d, strict=True):
        assert math.isclose(t.youngs_modulus, u.youngs_modulus * (1 + di))
        assert math.isclose(t.hole_radius, u.hole_radius * (1 - di))
        assert math.isclose(t.length, u.length * (1 + 2 * di))
        assert (t.backbone_diameter, t.poisson_ratio) == (u.backbone_diameter, u.poisson_ratio)
    assert true.cables == robot.cables


def test_exact_model_identifies_every_unit_and_estimates_the_torque() -> None:
    # no model error, no noise: only the estimator's constant-curvature approximation of the
    # Cosserat truth remains, which PHYSICS.md §4b measures at 1–35 % on random cases
    spec = small_spec(cases=12, extra=NO_ERRORS)
    rows = [r for r in run_cases(spec, 0, 12) if r["status"] == "ok"]
    assert len(rows) >= 10
    assert all(r["unit_ok"] for r in rows)
    assert all(r["observable"] == (r["unit_true"] >= 2) for r in rows)
    errs = [r["torque_err_rel"] for r in rows if r["unit_true"] >= 2]
    assert errs and np.median(errs) < 0.2
    # the article's torque is a different quantity for a point force: far from the truth
    art = [r["article_torque_err_rel"] for r in rows]
    assert np.median(art) > 0.3


def test_planar_in_plane_moment_is_recovered_exactly() -> None:
    # α = 0 everywhere and the moment about the bending axis y: eq. 19 is exact (§4b), so
    # only the rod's shear/extension compliance separates estimate and truth
    extra = NO_ERRORS + "[contact]\nkind = 'moment'\nangle_deg = 90.0\n[joints]\nalpha_deg = 0.0\n"
    rows = [r for r in run_cases(small_spec(cases=6, extra=extra), 0, 6) if r["status"] == "ok"]
    assert len(rows) >= 5 and all(r["unit_ok"] and r["sigma_true"] == 1.0 for r in rows)
    assert all(r["torque_err_rel"] == r["article_torque_err_rel"] for r in rows)
    assert max(r["torque_err_rel"] for r in rows) < SIM_REL
    assert all(math.isnan(r["force_err_rel"]) for r in rows)
    for r in rows:
        assert math.isclose(r["torque_est_Nmm"], r["torque_true_Nmm"], rel_tol=SIM_REL)


def test_tare_baseline_removes_the_modulus_error_from_identification() -> None:
    big = "[model_error]\nyoungs_modulus_rel = {dist = 'uniform', low = 0.15, high = 0.2}\n"
    model = run_cases(small_spec(cases=9, extra=big + "[contact]\nunit = 1\n"), 0, 9)
    tare = run_cases(
        small_spec(cases=9, extra=big + "[contact]\nunit = 1\n[estimator]\nbaseline = 'tare'\n"),
        0,
        9,
    )
    ok_model = [r["unit_ok"] for r in model if r["status"] == "ok"]
    ok_tare = [r["unit_ok"] for r in tare if r["status"] == "ok"]
    assert np.mean(ok_tare) > np.mean(ok_model)
    assert np.mean(ok_tare) >= 0.8


def test_friction_is_recorded_but_not_applied() -> None:
    spec = small_spec(cases=2, extra="[friction]\nmu = 0.3\n")
    free = run_cases(small_spec(cases=2), 0, 2)
    rows = run_cases(spec, 0, 2)
    assert all(r["mu"] == 0.3 and r["mu_applied"] is False for r in rows)
    # μ is drawn in the fixed order, so the remaining draws and results are unchanged
    assert [r["torque_est_Nmm"] for r in rows] == [r["torque_est_Nmm"] for r in free]
