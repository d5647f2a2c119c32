"""Calibration from free motion: μ, stiffness scales, refusals, file versions."""

import json

import numpy as np
import pytest

from cathsense.estimation import ContactEstimator, EstimatorConfig, estimate_batch
from cathsense.estimation.calibration import (
    CalibrationError,
    fit_calibration,
    load_calibration,
)
from cathsense.robot import load_robot
from tests.friction.conftest import free_log, planar_sweep, q_read, scaled

R1 = load_robot("article-1unit")
R3 = load_robot("article-3unit")


@pytest.mark.parametrize("reading", ["shape", "motor"])
@pytest.mark.parametrize("mu", [0.1, 0.2])
def test_recovers_mu_and_stiffness(mu, reading):
    """Known μ and a 10 % stiffness error, with the direction-dependent common shift of the
    end tensions a motor-driven plant has (a per-cable log-tension fit read it as μ), and q
    either the shape itself or read from the motor angles with T_motor (the runtime)."""
    true = scaled(R1, [1.1])  # the description's K is 10 % off
    q = planar_sweep(1)
    T, T_end, _ = free_log(R1, true, q, mu, noise=0.005, common_shift_N=0.3)
    from_motor = reading == "motor"
    q_in = q_read(R1, q, T, T_end) if from_motor else q
    cal = fit_calibration(R1, q_in, T, friction=True, stiffness=True,
                          q_from_motor_tension=from_motor)  # fmt: skip
    assert cal.friction is not None and cal.stiffness_scale is not None
    assert abs(cal.friction.mu - mu) <= 0.1 * mu  # issue target: within 10 %
    assert abs(cal.stiffness_scale[0] / 1.1 - 1) <= 0.02  # issue target: within 2 %
    assert cal.friction.reversals > 0 and cal.quality["residual_after_Nmm"][0] < 1.0


@pytest.mark.parametrize("mu", [0.1, 0.2])
def test_recovers_mu_on_the_reference_plant(mu):
    """The reference simulator's capstan (two-segment cable, slip-based sticking) through
    check H's sweep and bench reading: μ within 10 %."""
    from dataclasses import replace

    from cathsense.reproduce.check_h import _sweep
    from cathsense.sim import SimOptions

    opt = replace(SimOptions(), friction_mu_static=mu, friction_mu_kinetic=mu)
    q, T = _sweep(R1, opt, "sim", np.random.default_rng(9))
    cal = fit_calibration(R1, q, T, friction=True)
    assert cal.friction is not None
    assert abs(cal.friction.mu - mu) <= 0.1 * mu
    assert abs(cal.friction.mu - mu) <= 3 * cal.friction.mu_std + 0.03 * mu


def test_refuses_sweep_without_reversals():
    q = planar_sweep(1, planes_deg=(0,), per_leg=60)[:60]  # one way only
    T, _, _ = free_log(R1, R1, q, 0.2)
    with pytest.raises(CalibrationError, match="no cable ever reverses"):
        fit_calibration(R1, q, T, friction=True)


def test_refuses_sweep_without_wrap():
    q = planar_sweep(1, hi=6.0)
    q[..., 1] *= 0.2  # never more than ~1° of bend
    T, _, _ = free_log(R1, R1, q, 0.2)
    with pytest.raises(CalibrationError, match="never wrap"):
        fit_calibration(R1, q, T, friction=True)


def test_refuses_direction_tied_to_pose():
    # a circle at constant β, once round: cables reverse, but no pose is visited twice
    a = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    q = np.stack([a, np.full_like(a, 0.6)], -1)[:, None, :]
    T, _, _ = free_log(R1, R1, q, 0.2)
    with pytest.raises(CalibrationError, match="function of the pose"):
        fit_calibration(R1, q, T, friction=True)


def test_refuses_unit_never_bent():
    rng = np.random.default_rng(4)
    q = np.stack([rng.uniform(-np.pi, np.pi, (200, 3)), rng.uniform(0.1, 0.8, (200, 3))], -1)
    q[:, 2, 1] = rng.uniform(0.0, 0.05, 200)  # unit 3 stays within 3°
    T, _, _ = free_log(R3, R3, q, 0.0)
    with pytest.raises(CalibrationError, match="unit 3"):
        fit_calibration(R3, q, T, stiffness=True)


def test_version_2_round_trip_and_version_1_still_loads(tmp_path):
    q = planar_sweep(1)
    T, _, _ = free_log(R1, scaled(R1, [1.05]), q, 0.15)
    cal = fit_calibration(R1, q, T, friction=True, stiffness=True, q_from_motor_tension=False)
    p2 = tmp_path / "v2.json"
    cal.save(p2)
    back = load_calibration(p2)
    assert back.version == 2 and back.friction is not None
    assert back.friction.mu == cal.friction.mu
    np.testing.assert_array_equal(back.stiffness_scale, cal.stiffness_scale)
    # a version-1 file (the residual only) loads, with no friction and unit scales
    data = json.loads(p2.read_text())
    v1 = {k: data[k] for k in ("format", "robot", "samples", "rms_Nm", "coefficients")}
    v1["version"] = 1
    p1 = tmp_path / "v1.json"
    p1.write_text(json.dumps(v1))
    old = load_calibration(p1)
    assert old.version == 1 and old.friction is None and old.friction_compensation() is None
    qq = np.array([[0.3, 0.5]])
    B = np.asarray(data["coefficients"])
    from cathsense.statics import QuasiStaticModel

    np.testing.assert_allclose(
        old.baseline(R1)(qq),
        QuasiStaticModel(R1).moments(qq) + B @ np.r_[1.0, 0.5 * np.cos(0.3), 0.5 * np.sin(0.3)],
    )
    v1["version"] = 7
    p1.write_text(json.dumps(v1))
    with pytest.raises(CalibrationError, match="version"):
        load_calibration(p1)


def test_estimator_with_friction_on_simulated_log():
    """Free back-and-forth motion with μ = 0.2: without compensation the friction looks like
    contact; with the calibrated compensation the change of moment shrinks and no contact
    is reported outside the flagged (sticking) samples."""
    mu = 0.2
    q = planar_sweep(1, per_leg=25)
    T, _, _ = free_log(R1, R1, q, mu, noise=0.002, seed=3)
    cal = fit_calibration(R1, q, T, friction=True, q_from_motor_tension=False)
    t = np.arange(q.shape[0]) * 0.01
    cfg = EstimatorConfig(tension_noise_N=0.05)
    plain = estimate_batch(ContactEstimator(R1, cfg), t, q, T)
    comp = estimate_batch(ContactEstimator(R1, cfg, friction=cal.friction_compensation()), t, q, T)
    assert plain.friction_uncertain is None and comp.friction_uncertain is not None
    sure = ~comp.friction_uncertain
    assert sure.mean() > 0.5
    dm_plain = np.abs(plain.dM[sure]).max()
    dm_comp = np.abs(comp.dM[sure]).max()
    assert dm_comp < 0.2 * dm_plain
    assert (plain.contact_unit > 0).mean() > 0.5  # friction alone reads as contact
    assert np.all(comp.contact_unit[sure] == 0)
