"""Issue 17: true robots shared by their cases, the lab's calibration, held contacts with
an approach, contact-free cases, and the model uncertainty in the χ² test."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from cathsense.estimation import dM_noise_std
from cathsense.estimation.uncertainty import (
    ModelPrior,
    PriorSensitivity,
    equivalent_tension_std,
)
from cathsense.kinematics import arc_points, q_from_uv, uv_from_q
from cathsense.robot import load_robot
from cathsense.statics import QuasiStaticModel, driving_moments
from cathsense.sweep.case import run_cases
from cathsense.sweep.lab import calibrate, calibration_path, perturbed_robot, true_robot
from cathsense.sweep.press import Press, approach_step
from tests.sweep.conftest import small_spec

NO_ERRORS = (
    "[model_error]\nyoungs_modulus_rel = 0.0\nhole_radius_rel = 0.0\nlength_rel = 0.0\n"
    "[noise]\ntension_N = 0.0\n"
)


def test_cases_of_one_true_robot_share_it() -> None:
    spec = replace(small_spec(cases=6, chunk=3), cases_per_robot=3)
    rows = run_cases(spec, 0, 6)
    assert [r["robot"] for r in rows] == [0, 0, 0, 1, 1, 1]
    for col in ("dE_rel_1", "dr_rel_2", "noise_N", "mu"):
        assert rows[0][col] == rows[1][col] == rows[2][col]
        assert rows[2][col] != rows[3][col] or col == "mu"  # μ defaults to a constant 0
    assert rows[0]["alpha_deg_1"] != rows[1]["alpha_deg_1"]  # the poses are the case's own


def test_contact_free_cases_are_written_as_unit_zero_and_raise_no_alarm() -> None:
    spec = small_spec(cases=4, extra=NO_ERRORS + "[contact]\nfree_fraction = 1.0\n")
    rows = run_cases(spec, 0, 4)
    assert all(r["status"] == "ok" for r in rows)
    assert all(r["unit_true"] == 0 and r["torque_true_Nmm"] == 0.0 for r in rows)
    # the description is exact and the readings noise-free: the test must stay quiet
    assert all(r["unit_est"] == 0 and r["unit_ok"] for r in rows)
    assert all(math.isnan(r["torque_err_rel"]) for r in rows)


def test_the_approach_moves_the_contact_point_into_the_contact() -> None:
    robot = load_robot("article-3unit")
    q = np.radians([[30.0, 25.0], [-60.0, 35.0], [100.0, 20.0]])
    for unit in range(3):
        for angle in (0.0, 2.0):
            P = arc_points(robot, q, unit, np.array([0.6]))[0]
            d = math.cos(angle) * P[:3, 0] + math.sin(angle) * P[:3, 1]
            press = Press(q, unit, 0.6, d, np.zeros(3), "force")
            step = approach_step(robot, press, math.radians(10.0))
            assert math.isclose(float(np.max(np.linalg.norm(step, axis=1))), math.radians(10.0))
            before = q_from_uv(uv_from_q(q) - step)
            p0 = arc_points(robot, before, unit, np.array([0.6]))[0, :3, 3]
            moved = P[:3, 3] - p0
            # against the force the environment pushes back with, mostly along it
            assert float(moved @ d) < -0.5 * float(np.linalg.norm(moved))


def test_calibration_path_visits_every_pose_in_both_directions() -> None:
    spec = small_spec()
    poses, idx = calibration_path(spec)
    assert idx.size == round(spec.calibration_duration_s * spec.calibration_rate_Hz) + 1
    assert idx[0] == 0 and idx.max() == poses.shape[0] - 1
    steps = np.diff(idx)
    assert set(np.unique(steps)) == {-1, 1}  # forward and back along the same path
    lo, hi = np.radians(spec.calibration_beta_deg)
    assert np.all((poses[:, :, 1] >= lo - 1e-12) & (poses[:, :, 1] <= hi + 1e-12))


def test_the_lab_calibration_identifies_friction_and_stiffness_of_the_true_robot() -> None:
    # the plant's μ and the true modulus are known here, and the fit never sees them
    extra = (
        "[model_error]\nyoungs_modulus_rel = {dist = 'uniform', low = -0.1, high = 0.1}\n"
        "hole_radius_rel = 0.0\nlength_rel = 0.0\n[noise]\ntension_N = 0.02\n"
        "[friction]\nmu = 0.1\n[estimator]\nbaseline = 'calibrated'\n"
    )
    spec = small_spec(extra=extra)
    tr = true_robot(spec, 0)
    lab = calibrate(spec, tr)
    assert lab.calibration is not None and lab.note == ""
    fr = lab.calibration.friction
    assert fr is not None and abs(fr.mu - 0.1) < 0.01  # docs/friction.md: ±10 %
    assert lab.calibration.stiffness_scale is not None
    # q is the shape (no motor-angle reading), so the scale is K/K̂ (r exact here)
    np.testing.assert_allclose(lab.calibration.stiffness_scale, 1.0 + tr.dE, rtol=0.01)
    # the calibrated baseline predicts the true robot's free moments at poses off the path
    base = lab.calibration.baseline(spec.robot)
    truth = QuasiStaticModel(tr.robot)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.stack([rng.uniform(-np.pi, np.pi, 3), np.radians(rng.uniform(5, 45, 3))], 1)
        m_true = driving_moments(spec.robot, truth.tensions(q))
        m_nom = QuasiStaticModel(spec.robot).moments(q)
        err_cal = float(np.max(np.abs(base(q) - m_true)))
        err_nom = float(np.max(np.abs(m_nom - m_true)))
        assert err_cal < 0.3 * err_nom


def test_calibrated_sweep_rows_carry_the_fitted_mu() -> None:
    extra = "[friction]\nmu = 0.05\n[estimator]\nbaseline = 'calibrated'\n"
    rows = run_cases(small_spec(cases=3, extra=extra), 0, 3)
    assert all(r["status"] == "ok" and r["baseline"] == "calibrated" for r in rows)
    assert all(abs(r["mu_fit"] - 0.05) < 0.01 for r in rows)
    assert len({r["mu_fit"] for r in rows}) == 1  # one calibration for the robot's cases


def test_prior_sensitivity_matches_sampled_robots() -> None:
    # first-order propagation against robots drawn from the prior (independent of it)
    robot = load_robot("article-3unit")
    prior = ModelPrior(0.05, 0.01, 0.01)
    sens = PriorSensitivity(robot, prior)
    q = np.radians([[20.0, 30.0], [140.0, 25.0], [-80.0, 40.0]])
    cov = sens.moment_cov(q)
    rng = np.random.default_rng(11)
    m0 = driving_moments(robot, QuasiStaticModel(robot).tensions(q))
    draws = []
    for _ in range(400):
        d = rng.standard_normal((3, 3)) * np.array([0.05, 0.01, 0.01])
        true = perturbed_robot(robot, d[:, 0], d[:, 1], d[:, 2])
        draws.append(driving_moments(robot, QuasiStaticModel(true).tensions(q)) - m0)
    sampled = np.einsum("kni,knj->nij", np.array(draws), np.array(draws)) / len(draws)
    for i in range(3):
        np.testing.assert_allclose(np.trace(cov[i]), np.trace(sampled[i]), rtol=0.2)
    std = sens.moment_std(q)
    assert np.all(std**2 >= np.trace(cov, axis1=1, axis2=2) / 2 - 1e-18)


def test_equivalent_tension_std_gives_the_combined_moment_std() -> None:
    robot = load_robot("article-3unit")
    m = np.array([1e-4, 3e-4, 0.0])
    T_std = equivalent_tension_std(robot, m, 0.05)
    assert T_std.shape == (3, 3)
    for i in range(3):
        got = dM_noise_std(robot, float(T_std[i, 0]))[i]
        assert math.isclose(got, math.hypot(dM_noise_std(robot, 0.05)[i], m[i]), rel_tol=1e-12)


def test_model_uncertainty_in_the_test_cuts_false_unit_calls() -> None:
    big = "[model_error]\nyoungs_modulus_rel = {dist = 'uniform', low = -0.15, high = 0.15}\n"
    base = big + "[contact]\nunit = 1\nfree_fraction = 0.0\n[estimator]\nuncertainty = "
    plain = run_cases(small_spec(cases=8, extra=base + "'none'\n"), 0, 8)
    aware = run_cases(small_spec(cases=8, extra=base + "'prior'\n"), 0, 8)
    # unit-1 contacts with the model baseline are reported on distal units without it
    wrong_plain = sum(r["unit_est"] > 1 for r in plain)
    wrong_aware = sum(r["unit_est"] > 1 for r in aware)
    assert wrong_aware < wrong_plain
    assert all(
        a["tension_std_eff_N"] > p["tension_std_eff_N"] for a, p in zip(aware, plain, strict=True)
    )


def test_cumulative_covariance_matches_sampled_robots_and_is_unit_local() -> None:
    from cathsense.estimation.uncertainty import cumulative

    robot = load_robot("article-3unit")
    sens = PriorSensitivity(robot, ModelPrior(0.05, 0.0, 0.0))
    q = np.radians([[20.0, 30.0], [140.0, 25.0], [-80.0, 40.0]])
    cov = sens.cumulative_cov(q)
    rng = np.random.default_rng(12)
    m0 = driving_moments(robot, QuasiStaticModel(robot).tensions(q))
    draws = []
    for _ in range(400):
        d = rng.standard_normal(3) * 0.05
        true = perturbed_robot(robot, d, np.zeros(3), np.zeros(3))
        draws.append(cumulative(driving_moments(robot, QuasiStaticModel(true).tensions(q)) - m0))
    S = np.array(draws)
    sampled = np.einsum("kni,knj->nij", S, S) / len(draws)
    np.testing.assert_allclose(cov, sampled, rtol=0.25, atol=1e-3 * float(np.abs(cov).max()))
    # a modulus error of unit i moves S_i along unit i's bending direction only: rank one
    ev = np.linalg.eigvalsh(cov)
    assert np.all(ev[:, 0] < 1e-4 * ev[:, 1])


def test_cumulative_test_identifies_more_units_under_the_prior() -> None:
    extra = (
        "[contact]\nfree_fraction = 0.0\ntorque_Nmm = {dist = 'uniform', low = 20.0, high = 60.0}\n"
        "[estimator]\ntest = "
    )
    per_unit = run_cases(small_spec(cases=9, extra=extra + "'estimator'\n"), 0, 9)
    cum = run_cases(small_spec(cases=9, extra=extra + "'cumulative'\n"), 0, 9)
    assert sum(r["unit_ok"] for r in cum) > sum(r["unit_ok"] for r in per_unit)
    assert sum(r["unit_ok"] for r in cum) >= 6


def test_stick_policy_is_parsed_and_checked() -> None:
    from cathsense.sweep.spec import SweepFileError, parse_sweep
    from tests.sweep.conftest import MINIMAL

    assert parse_sweep(MINIMAL).estimator_stick_policy == "cable"
    spec = parse_sweep(MINIMAL + "[estimator]\nstick_policy = 'unit'\n")
    assert spec.estimator_stick_policy == "unit"
    try:
        parse_sweep(MINIMAL + "[estimator]\nstick_policy = 'cables'\n")
    except SweepFileError as exc:
        assert "estimator.stick_policy" in str(exc)
    else:
        raise AssertionError("a bad stick_policy was accepted")


@seed(21)
@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(1e-12, 1e-6), min_size=3, max_size=3),
       st.lists(st.floats(0.0, 1e-6), min_size=9, max_size=9))  # fmt: skip
def test_cumulative_covariance_takes_each_units_2x2_noise(
    var: list[float], extra: list[float]
) -> None:
    from cathsense.estimation.dm_noise import dM_cov, isotropic_cov
    from cathsense.estimation.uncertainty import cumulative_cov

    robot = load_robot("article-3unit")
    prior = np.zeros((3, 2, 2))
    v = np.asarray(var)
    # isotropic variances as (N,) or as (N, 2, 2): the same S covariance
    np.testing.assert_allclose(cumulative_cov(prior, v), cumulative_cov(prior, isotropic_cov(v)))
    # a stuck cable's covariance: S_i's is the sum over the units k ≥ i, PSD
    C = isotropic_cov(v) + dM_cov(robot, np.asarray(extra).reshape(3, 3), floor_N=0.0)
    got = cumulative_cov(prior, C)
    for i in range(3):
        np.testing.assert_allclose(got[i], C[i:].sum(axis=0), rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(got) >= -1e-18)
