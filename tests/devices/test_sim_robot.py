"""The sim robot backend (PD motors over a plant) and the kinematic testing plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cathsense.devices.robot import RobotBackendError, open_robot
from cathsense.devices.robot.plant import (
    KinematicPlant,
    make_plant,
    moments_from_tensions,
)
from cathsense.devices.robot.sim import MotorModel, SimRobot
from cathsense.kinematics import motor_angles
from cathsense.robot import load_robot
from cathsense.statics import QuasiStaticModel
from tests.tolerances import EXACT, SOLVER

ROBOT = load_robot("article-3unit")
Q = np.radians([[0.0, 20.0], [90.0, 30.0], [45.0, 40.0]])
QUIET = MotorModel(torque_noise_Nm=0.0, torque_quantum_Nm=0.0)


def _sim(**kw: object) -> SimRobot:
    kw.setdefault("clock", None)
    b = SimRobot(ROBOT, **kw)  # type: ignore[arg-type]
    b.open()
    return b


q_strategy = arrays(
    float,
    (3, 2),
    elements=st.floats(0.0, 1.0, allow_nan=False),
).map(lambda a: np.column_stack([a[:, 0] * 2 * math.pi - math.pi, a[:, 1] * math.radians(80)]))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(q_strategy)
def test_kinematic_plant_satisfies_the_free_space_balance(q: np.ndarray) -> None:
    plant = KinematicPlant(ROBOT)
    # the motor angles that hold q with the cables stretched by the balance's tensions
    held = motor_angles(ROBOT, q, QuasiStaticModel(ROBOT).tensions(q, []))
    T, q_out = plant.tensions(held)
    M = moments_from_tensions(ROBOT, T)
    S = np.cumsum(M[::-1], axis=0)[::-1]  # Σ_{k ≥ i} M_k
    K_over_L = ROBOT.bending_stiffness / ROBOT.lengths
    need = K_over_L[:, None] * q[:, 1:2] * np.column_stack([-np.sin(q[:, 0]), np.cos(q[:, 0])])
    np.testing.assert_allclose(S, need, atol=SOLVER * np.abs(need).max() + 1e-15)
    np.testing.assert_allclose(T.min(axis=1), ROBOT.cables.min_tension, atol=EXACT)
    uv = q[:, 1:2] * np.column_stack([np.cos(q[:, 0]), np.sin(q[:, 0])])
    uv_out = q_out[:, 1:2] * np.column_stack([np.cos(q_out[:, 0]), np.sin(q_out[:, 0])])
    np.testing.assert_allclose(uv_out, uv, atol=1e-12)


def test_delta_M_injection_shows_in_the_cable_moments() -> None:
    dM = np.array([[0.0, 0.0], [0.003, -0.002], [0.0, 0.0]])
    theta = motor_angles(ROBOT, Q)
    base = moments_from_tensions(ROBOT, KinematicPlant(ROBOT).tensions(theta)[0])
    hit = moments_from_tensions(
        ROBOT, make_plant("kinematic", ROBOT, delta_M_Nm=dM).tensions(theta)[0]
    )
    np.testing.assert_allclose(hit - base, dM, atol=1e-15)
    with pytest.raises(ValueError, match="delta_M_Nm"):
        KinematicPlant(ROBOT, delta_M_Nm=np.zeros((2, 2)))


def test_motors_track_and_torque_reads_the_cable_load() -> None:
    b = _sim(motor=QUIET)
    b.enable()
    theta = motor_angles(ROBOT, Q, QuasiStaticModel(ROBOT).tensions(Q, []))  # stretch in
    b.command(theta)
    b.advance(0.5)
    s = b.read()
    T_true, q_true = b.plant_state
    tau_load = ROBOT.actuation.torque_from_tension(T_true)
    # PD steady state: θ = θ_ref − τ_load / k_p
    np.testing.assert_allclose(s.position_rad, theta - tau_load / QUIET.kp_Nm_per_rad, atol=1e-9)
    np.testing.assert_allclose(s.torque_Nm, tau_load, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(ROBOT.actuation.tension_from_torque(s.torque_Nm), T_true, rtol=1e-6)
    assert np.abs(np.degrees(q_true - Q)).max() < 0.5


def test_torque_noise_is_seeded_gaussian_and_quantised() -> None:
    noisy = MotorModel(torque_noise_Nm=1e-3, torque_quantum_Nm=0.0)
    a, b = _sim(motor=noisy, seed=7), _sim(motor=noisy, seed=7)
    ra = np.array([a.read().torque_Nm for _ in range(400)])
    rb = np.array([b.read().torque_Nm for _ in range(400)])
    np.testing.assert_array_equal(ra, rb)
    std = (ra - ra.mean(axis=0)).std()
    assert 0.9e-3 < std < 1.1e-3
    q = _sim(motor=MotorModel(torque_noise_Nm=1e-3, torque_quantum_Nm=2e-3), seed=1)
    vals = np.array([q.read().torque_Nm for _ in range(50)])
    np.testing.assert_allclose(vals / 2e-3, np.round(vals / 2e-3), atol=1e-9)


def test_torque_saturates_at_the_limit() -> None:
    m = MotorModel(torque_noise_Nm=0.0, torque_quantum_Nm=0.0, max_speed_rad_s=1e6)
    b = _sim(motor=m)
    b.enable()
    b.command(np.full((3, 3), 1.0))
    peak = 0.0
    for _ in range(100):
        b.advance(b.dt_s)
        peak = max(peak, float(np.abs(b.read().torque_Nm).max()))
    assert peak == pytest.approx(m.torque_limit_Nm)
    b.advance(0.5)
    np.testing.assert_allclose(b.read().position_rad, 1.0, atol=0.01)


def test_hold_drops_set_points_and_enable_resumes() -> None:
    b = _sim(motor=QUIET)
    b.enable()
    b.command(np.full((3, 3), 0.05))
    b.advance(0.2)
    b.hold("watchdog")
    held = b.read().position_rad
    b.command(np.full((3, 3), 0.5))
    b.advance(0.2)
    s = b.read()
    assert s.held and s.fault == "watchdog"
    np.testing.assert_allclose(s.position_rad, held, atol=1e-3)
    b.enable()
    assert b.read().fault is None and not b.read().held
    b.command(np.full((3, 3), 0.1))
    b.advance(0.3)
    np.testing.assert_allclose(b.read().position_rad, 0.1, atol=2e-3)
    b.inject_fault("drive 2 over-current")
    assert b.read().fault == "drive 2 over-current" and b.read().held


def test_plant_runs_at_its_own_rate_and_any_plant_drops_in() -> None:
    class CountingPlant:
        def __init__(self) -> None:
            self.robot = ROBOT
            self.calls = 0
            self.inner = KinematicPlant(ROBOT)

        def tensions(self, motor_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            self.calls += 1
            return self.inner.tensions(motor_rad)

    plant = CountingPlant()
    b = _sim(plant=plant, dt_s=5e-4, plant_period_s=5e-3)
    calls0 = plant.calls
    b.advance(0.1)  # 200 motor steps → 20 plant calls
    assert plant.calls - calls0 == 20


def test_wall_clock_advances_the_model() -> None:
    now = [10.0]
    b = SimRobot(ROBOT, clock=lambda: now[0])
    with b:
        b.enable()
        now[0] += 0.0105
        assert b.read().t_s == pytest.approx(10.0105, abs=b.dt_s)


def test_start_configuration() -> None:
    b = _sim(start_q=Q, motor=QUIET)
    np.testing.assert_allclose(b.read().position_rad, motor_angles(ROBOT, Q), atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start_q": np.zeros((2, 2))}, "start_q"),
        ({"start_motor_rad": np.full((3, 3), np.inf)}, "start_motor_rad"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"plant_period_s": 1e-5}, "plant_period_s"),
        ({"plant": "nope"}, "plant: unknown"),
        ({"motor": None, "plant": KinematicPlant(load_robot("article-1unit"))}, "plant: built"),
    ],
)
def test_bad_construction_names_the_field(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SimRobot(ROBOT, clock=None, **kwargs)  # type: ignore[arg-type]


def test_bad_motor_model_names_the_field() -> None:
    with pytest.raises(ValueError, match="kp_Nm_per_rad"):
        MotorModel(kp_Nm_per_rad=-1.0)


def test_non_finite_set_point_is_refused() -> None:
    b = _sim()
    b.enable()
    bad = np.zeros((3, 3))
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match="unit 3, cable 1"):
        b.command(bad)
    with pytest.raises(ValueError, match="shape"):
        b.command(np.zeros(9))


def test_registry_and_closed_backend() -> None:
    with pytest.raises(RobotBackendError, match="unknown robot backend 'x'"):
        open_robot("x")
    b = open_robot("sim", robot="article-1unit", clock=None)
    assert b.n_units == 1
    b.close()
    with pytest.raises(RobotBackendError, match="not open"):
        b.command(np.zeros((1, 3)))


# --- drive friction (issue 16) ------------------------------------------------------------

FRICTION = MotorModel(coulomb_Nm=5e-4, torque_noise_Nm=0.0, torque_quantum_Nm=0.0)


def _stream(b: SimRobot, theta0: np.ndarray, v: float, duration_s: float) -> list:
    """Command θ0 + v·t every 1 ms (a set-point stream) and read after each."""
    out = []
    for k in range(round(duration_s / 1e-3)):
        b.command(theta0 + v * (k + 1) * 1e-3)
        b.advance(1e-3)
        out.append((b.read(), b.load_tension_N))
    return out


@pytest.mark.parametrize("v", [0.5, -0.5])
def test_steady_sliding_reads_load_plus_viscous_plus_coulomb(v: float) -> None:
    b = _sim(motor=FRICTION, start_q=Q)
    b.enable()
    theta0 = motor_angles(ROBOT, Q)
    samples = _stream(b, theta0, v, 0.3)
    s, T = samples[-1]
    load = ROBOT.actuation.torque_from_tension(T)
    expect = load + FRICTION.damping_Nm_s * v + FRICTION.coulomb_Nm * np.sign(v)
    # the load changes by ~1e-5 N·m over the half interval the mean torque lags it
    np.testing.assert_allclose(s.torque_Nm, expect, atol=2e-5)
    _, T0 = samples[-2]
    mid = ROBOT.actuation.torque_from_tension(0.5 * (T + T0))
    np.testing.assert_allclose(s.torque_Nm, mid + expect - load, atol=1e-7)
    # a set-point stream is followed smoothly: no stick-slip at the steps of 1 ms
    speeds = np.diff([x[0].position_rad for x in samples[-50:]], axis=0) / 1e-3
    np.testing.assert_allclose(speeds, v, rtol=1e-3)


def test_a_motor_at_rest_sticks_inside_the_coulomb_band() -> None:
    b = _sim(motor=FRICTION, start_q=Q)
    b.enable()
    theta0 = motor_angles(ROBOT, Q)
    _stream(b, theta0, 0.5, 0.1)
    b.advance(0.2)  # the last set-point held: the motors settle and stick
    s1 = b.read()
    b.advance(0.1)
    s2 = b.read()
    np.testing.assert_array_equal(s1.position_rad, s2.position_rad)  # stuck, not creeping
    assert np.all(b._omega == 0.0)
    load = ROBOT.actuation.torque_from_tension(b.plant_state[0])
    assert np.all(np.abs(s2.torque_Nm - load) <= FRICTION.coulomb_Nm + 1e-12)
    # the held error stays within what the friction can hold: |k_p·e − τ_load| ≤ τ_c
    err = b._ref - s2.position_rad
    assert np.all(np.abs(FRICTION.kp_Nm_per_rad * err - load) <= FRICTION.coulomb_Nm + 1e-9)


def test_coulomb_friction_stays_stable_through_steps_and_saturation() -> None:
    m = MotorModel(coulomb_Nm=2e-3, torque_noise_Nm=0.0, torque_quantum_Nm=0.0)
    b = _sim(motor=m)
    b.enable()
    for target in (0.5, -0.3, 0.0, 0.2):
        b.command(np.full((3, 3), target))
        b.advance(0.3)
        s = b.read()
        assert np.all(np.isfinite(s.position_rad)) and np.all(np.isfinite(s.torque_Nm))
        # settles within the band the friction can hold against the cable load and k_p
        np.testing.assert_allclose(s.position_rad, target, atol=3e-3)
    with pytest.raises(ValueError, match="coulomb_Nm"):
        MotorModel(coulomb_Nm=1.0)
