"""One case: deterministic in (seed, k), perturbs the right fields, scores the estimator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cathsense.robot import load_robot
from cathsense.sweep.case import columns, perturbed_robot, run_case, run_cases
from tests.sweep.conftest import small_spec
from tests.tolerances import SIM_REL

NO_ERRORS = (
    "[model_error]\nyoungs_modulus_rel = 0.0\nhole_radius_rel = 0.0\nlength_rel = 0.0\n"
    "[noise]\ntension_N = 0.0\n"
)
# A moment about x_(c−1) on units bent about y (α = 0): the loaded end disk has turned by
# β from frame {c−1}, so the moment has a component along the backbone there and twists
# the NiTi backbone (check D's case). The constant-curvature model ignores torsion; the
# rod model does not.
TWISTING_MOMENT = NO_ERRORS + (
    "[contact]\nkind = 'moment'\nunit = 3\nangle_deg = 0.0\ntorque_Nmm = 40.0\n"
    "free_fraction = 0.0\n"
    "[joints]\nalpha_deg = 0.0\nbeta_deg = {dist = 'uniform', low = 20.0, high = 50.0}\n"
)
# the rod model against the cable-held reference: check D measures ≤ 0.1 % for moments;
# the constant-curvature model errs by 10–80 % there (docs/estimation.md)
ROD_REL = 0.01
CC_TWIST_REL = 0.05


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
    every = [r for r in run_cases(spec, 0, 12) if r["status"] == "ok"]
    assert all(r["unit_ok"] for r in every)  # contact-free ones included: no false alarm
    rows = [r for r in every if r["unit_true"] > 0]
    assert len(rows) >= 8
    assert all(r["observable"] == (r["unit_true"] >= 2) for r in rows)
    errs = [r["torque_err_rel"] for r in rows if r["unit_true"] >= 2]
    assert errs and np.median(errs) < 0.2
    # the article's torque is a different quantity for a point force: far from the truth
    art = [r["article_torque_err_rel"] for r in rows]
    assert np.median(art) > 0.3


@pytest.mark.parametrize("hold", ["cables", "end-disk"])
def test_planar_in_plane_moment_is_recovered_exactly(hold: str) -> None:
    # α = 0 everywhere and the moment about the bending axis y: eq. 19 is exact (§4b), so
    # only the rod's shear/extension compliance separates estimate and truth. Nothing
    # twists, so holding the cables or the end disks is the same.
    extra = NO_ERRORS + "[contact]\nkind = 'moment'\nangle_deg = 90.0\nfree_fraction = 0.0\n"
    extra += f"[joints]\nalpha_deg = 0.0\n[reference]\nhold = '{hold}'\n"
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


def test_friction_acts_on_the_readings_with_the_same_draws() -> None:
    extra = NO_ERRORS + "[contact]\nfree_fraction = 0.0\n"
    free = run_cases(small_spec(cases=3, extra=extra), 0, 3)
    rows = run_cases(small_spec(cases=3, extra=extra + "[friction]\nmu = 0.1\n"), 0, 3)
    assert all(r["mu"] == 0.1 and r["mu_applied"] is True for r in rows)
    assert [r["unit_true"] for r in rows] == [r["unit_true"] for r in free]
    # μ acts (on the motor-side readings), so the estimates differ
    assert all(a["torque_est_Nmm"] != b["torque_est_Nmm"] for a, b in zip(rows, free, strict=True))


def test_rod_observation_recovers_a_twisting_moment_that_cc_misses() -> None:
    cases = 3
    cc_extra = TWISTING_MOMENT + "[estimator]\nobservation = 'cc'\n"
    cc = run_cases(small_spec(cases=cases, extra=cc_extra), 0, cases)
    rod_extra = TWISTING_MOMENT + "[estimator]\nobservation = 'rod'\n"  # the default
    rod = run_cases(small_spec(cases=cases, extra=rod_extra), 0, cases)
    for a, b in zip(cc, rod, strict=True):
        assert a["status"] == b["status"] == "ok", (a["message"], b["message"])
        assert a["unit_ok"] and b["unit_ok"]
        assert (a["observation"], b["observation"]) == ("cc", "rod")
        assert a["hold"] == b["hold"] == "cables"
        assert b["torque_err_rel"] < ROD_REL < CC_TWIST_REL < a["torque_err_rel"]


def test_end_disk_hold_gives_other_rows_from_the_same_draws() -> None:
    cases = 3
    cables = run_cases(small_spec(cases=cases, extra=TWISTING_MOMENT), 0, cases)
    extra = TWISTING_MOMENT + "[reference]\nhold = 'end-disk'\n"
    end_disk = run_cases(small_spec(cases=cases, extra=extra), 0, cases)
    sampled = [c for c in columns(3) if c.startswith(("dE_", "dr_", "dL_", "alpha_", "beta_"))]
    for a, b in zip(cables, end_disk, strict=True):
        assert (a["status"], b["status"]) == ("ok", "ok")
        assert (a["hold"], b["hold"]) == ("cables", "end-disk")
        assert all(a[c] == b[c] for c in sampled)
        # the same load, held differently: another truth, another reading
        assert a["torque_est_Nmm"] != b["torque_est_Nmm"]
        assert abs(a["torque_err_rel"] - b["torque_err_rel"]) > CC_TWIST_REL


def test_a_cable_hold_that_fails_is_a_simulator_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    from cathsense.reproduce import holds

    def fail(*args: object, **kwargs: object) -> None:
        raise holds.HoldError("cable-length hold: |Δuv| = 0.3 rad left")

    monkeypatch.setattr(holds, "solve_cables_held", fail)
    row = run_case(small_spec(cases=1), 0)
    assert row["status"] == "sim_failed"
    assert row["message"] == "cable-length hold: |Δuv| = 0.3 rad left"
    assert math.isnan(row["torque_err_rel"]) and row["unit_est"] == 0
    # the end-disk hold does not go through it
    assert (
        run_case(small_spec(cases=1, extra="[reference]\nhold = 'end-disk'\n"), 0)["status"] == "ok"
    )
