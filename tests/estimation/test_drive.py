"""The drive observer: identities on exact motion, bad samples, and against the sim plant."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.devices.robot.sim import MotorModel, SimRobot
from cathsense.estimation.drive import DriveObserver, DriveParams, ObserverConfig
from cathsense.kinematics import motor_angles
from cathsense.robot import Drive, load_robot

R1 = load_robot("article-1unit")
R3 = load_robot("article-3unit")
J, B, C = 3e-6, 2e-4, 8e-4
PARAMS = DriveParams.create(1, J, B, C)
C_T = R1.actuation.tension_from_torque(1.0)  # N per N·m


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(2e-4, 3e-3), min_size=6, max_size=12),
    st.floats(0.2, 3.0),
    st.floats(-400.0, 400.0),
    st.floats(0.0, 0.05),
)
def test_exact_for_constant_acceleration_at_irregular_times(dts, v0, acc, load_Nm):
    """θ = θ₀ + v₀t + a t²/2 with mean drive torques over each interval: from the fourth
    sample on (three intervals: the velocity at the previous sample is known), the load
    comes back exactly, whatever the sample intervals."""
    t = np.concatenate([[0.0], np.cumsum(dts)])
    t = t[t <= 2.0 * v0 / max(abs(acc), 1e-9) * 0.45] if acc < 0 else t  # stay moving forward
    if t.size < 5:
        return
    theta = 0.1 + v0 * t + 0.5 * acc * t**2
    obs = DriveObserver(PARAMS, R1.actuation)
    for k in range(t.size):
        if k == 0:
            tau = np.full((1, 3), load_Nm)
        else:
            dt = t[k] - t[k - 1]
            wbar = (theta[k] - theta[k - 1]) / dt
            tau = np.full((1, 3), J * acc + B * wbar + C + load_Nm)  # the interval's mean
        r = obs.update(float(t[k]), np.full((1, 3), theta[k]), tau)
        assert np.all(np.isfinite(r.tension_N)) and np.all(np.isfinite(r.tension_std_N))
        if k >= 3:
            np.testing.assert_allclose(r.tension_N, C_T * load_Nm, atol=1e-9)
            np.testing.assert_allclose(r.velocity_rad_s, v0 + acc * t[k], rtol=1e-9, atol=1e-9)


def test_at_rest_coulomb_is_an_interval_not_a_guess():
    obs = DriveObserver(PARAMS, R1.actuation, ObserverConfig(tension_noise_N=0.0))
    for k in range(5):
        r = obs.update(k * 1e-3, np.zeros((1, 3)), np.full((1, 3), 0.01))
    np.testing.assert_allclose(r.tension_N, C_T * 0.01)  # no sign guessed
    np.testing.assert_allclose(r.model_std_N, C_T * C)  # the whole ±τ_c band


def test_bad_samples_are_held_and_never_nan():
    obs = DriveObserver(PARAMS, R1.actuation)
    good = obs.update(0.0, np.zeros((1, 3)), np.full((1, 3), 0.01))
    assert good.valid and not good.speed_known  # first sample: speed unknown
    bad = obs.update(1e-3, np.array([[0.0, math.nan, 0.0]]), np.full((1, 3), 0.01))
    assert not bad.valid
    np.testing.assert_array_equal(bad.tension_N, good.tension_N)
    inf = obs.update(2e-3, np.zeros((1, 3)), np.full((1, 3), math.inf))
    wrong = obs.update(3e-3, np.zeros((2, 3)), np.zeros((2, 3)))
    for r in (bad, inf, wrong):
        assert not r.valid and np.all(np.isfinite(r.tension_N))
        assert np.all(np.isfinite(r.tension_std_N))
    # after the bad run the differences restart: speed unknown again, then known
    r1 = obs.update(4e-3, np.zeros((1, 3)), np.full((1, 3), 0.01))
    r2 = obs.update(5e-3, np.full((1, 3), 1e-3), np.full((1, 3), 0.01))
    assert r1.valid and not r1.speed_known and r2.speed_known
    # a repeated time: the new torque through the last drive torque, state kept
    r3 = obs.update(5e-3, np.full((1, 3), 1e-3), np.full((1, 3), 0.02))
    np.testing.assert_allclose(r3.tension_N - r2.tension_N, C_T * 0.01)
    np.testing.assert_array_equal(r3.velocity_rad_s, r2.velocity_rad_s)
    # time running back, or a long gap: a restart, never NaN
    r4 = obs.update(1e-3, np.zeros((1, 3)), np.full((1, 3), 0.01))
    r5 = obs.update(10.0, np.zeros((1, 3)), np.full((1, 3), 0.01))
    assert not r4.speed_known and not r5.speed_known and np.all(np.isfinite(r5.tension_N))


def test_params_and_config_name_the_bad_field():
    with pytest.raises(ValueError, match="coulomb_Nm"):
        DriveParams.create(1, J, B, -1.0)
    with pytest.raises(ValueError, match="stick_speed_rad_s"):
        ObserverConfig(stick_speed_rad_s=0.0)
    with pytest.raises(ValueError, match="torque_sampling"):
        ObserverConfig(torque_sampling="filtered")
    with pytest.raises(ValueError, match="actuation"):
        DriveObserver(PARAMS)
    p = DriveParams.from_robot(R3)
    assert p.inertia_kg_m2.shape == (3, 3)
    np.testing.assert_allclose(p.coulomb_std, R3.drive.relative_std * R3.drive.coulomb_Nm)


# --- against the sim plant -------------------------------------------------------------


def _fast_sweep(robot, motor, duration_s, seed=0):
    """Every unit on a multi-sine in (u, v), commanded at 1 kHz straight to the backend:
    motor speeds up to ~5 rad/s with accelerations of hundreds of rad/s². Returns the
    samples (t, θ, τ), the plant's true tensions over each sample interval ("T") and at
    each sample ("T_at"), each (T, N, 3)."""
    rng = np.random.default_rng(seed)
    n = robot.n_units
    f = rng.uniform(0.5, 8.0, (4, n, 2))
    ph = rng.uniform(0, 2 * np.pi, (4, n, 2))
    amp = 0.3 / (1 + f)

    def q_of(t):
        uv = 0.3 + (amp * np.sin(2 * np.pi * f * t + ph)).sum(axis=0)
        return np.stack([np.arctan2(uv[:, 1], uv[:, 0]), np.hypot(uv[:, 0], uv[:, 1])], -1)

    b = SimRobot(robot, plant="kinematic", clock=None, start_q=q_of(0.0), motor=motor, seed=seed)
    b.open()
    b.enable()
    out = {"t": [], "th": [], "tau": [], "T": []}
    for k in range(round(duration_s / 1e-3)):
        b.command(motor_angles(robot, q_of((k + 1) * 1e-3)))
        b.advance(1e-3)
        s = b.read()
        out["t"].append(s.t_s)
        out["th"].append(s.position_rad)
        out["tau"].append(s.torque_Nm)
        out["T"].append(b.load_tension_N)
    b.close()
    res = {k: np.array(v) for k, v in out.items()}
    res["T_at"] = res["T"].copy()  # at the sample's instant (what its q stretches under)
    # a reading is its interval's mean: the truth to compare with is the load's mean there
    res["T"][1:] = 0.5 * (res["T"][1:] + res["T"][:-1])
    return res


def _errors(robot, log, params, skip=20):
    obs = DriveObserver(params, robot.actuation)
    raw, err, std = [], [], []
    for k in range(log["t"].shape[0]):
        r = obs.update(float(log["t"][k]), log["th"][k], log["tau"][k])
        raw.append(robot.actuation.tension_from_torque(log["tau"][k]) - log["T"][k])
        err.append(r.tension_N - log["T"][k])
        std.append(r.tension_std_N)
    return np.array(raw)[skip:], np.array(err)[skip:], np.array(std)[skip:]


@pytest.fixture(scope="module")
def fast_log():
    motor = MotorModel(inertia_kg_m2=J, damping_Nm_s=B, coulomb_Nm=C)
    return _fast_sweep(R1, motor, 2.0)


@pytest.fixture(scope="module")
def quiet_log():
    motor = MotorModel(inertia_kg_m2=J, damping_Nm_s=B, coulomb_Nm=C, torque_noise_Nm=0.0,
                       torque_quantum_Nm=0.0)  # fmt: skip
    return _fast_sweep(R1, motor, 1.0, seed=1)


PARAMS_20 = DriveParams.create(1, J, B, C, 0.2 * J, 0.2 * B, 0.2 * C)


def test_observer_reads_the_plant_tension_in_fast_free_motion(quiet_log, fast_log):
    raw, err, _ = _errors(R1, quiet_log, PARAMS_20)
    rms_raw, rms = np.sqrt(np.mean(raw**2)), np.sqrt(np.mean(err**2))
    assert rms_raw > 0.15  # the drive's own torque, read as tension: 0.2 N rms
    assert rms < 0.1 * rms_raw  # through the model (noise-free readings)
    # with the reading's noise and ‰ quantum (0.2 N steps) the rest is that noise
    raw, err, std = _errors(R1, fast_log, PARAMS_20)
    assert np.sqrt(np.mean(err**2)) < 0.4 * np.sqrt(np.mean(raw**2))
    assert np.mean(np.abs(err) > 4 * std) < 1e-3  # the uncertainty covers the error


@pytest.mark.parametrize(("fj", "fb"), [(1.2, 0.8), (0.8, 1.2), (1.2, 1.2), (0.8, 0.8)])
def test_mismatched_drive_model_degrades_gracefully(fast_log, fj, fb):
    """The observer's J and b 20 % off the plant's: the error grows, stays well below the
    uncompensated one, and the 20 % relative uncertainty covers it."""
    params = DriveParams.create(1, fj * J, fb * B, C, 0.2 * fj * J, 0.2 * fb * B, 0.2 * C)
    raw, err, std = _errors(R1, fast_log, params)
    assert np.sqrt(np.mean(err**2)) < 0.5 * np.sqrt(np.mean(raw**2))
    assert np.abs(err).max() < np.abs(raw).max()
    assert np.mean(np.abs(err) > 4 * std) < 2e-3


def test_default_drive_matches_the_sim_default():
    """The sim without a MotorModel runs the robot file's drive: plant and model agree."""
    b = SimRobot(R1, clock=None)
    d = R1.drive
    assert b.motor.inertia_kg_m2 == d.rotor_inertia_kg_m2
    assert b.motor.damping_Nm_s == d.viscous_Nm_s_per_rad
    assert b.motor.coulomb_Nm == d.coulomb_Nm > 0
    custom = replace(R1, drive=Drive(3e-6, 0.0, 0.0))
    assert SimRobot(custom, clock=None).motor.coulomb_Nm == 0.0
