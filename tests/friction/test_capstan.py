"""The capstan law and the direction hysteresis (cathsense.estimation.friction)."""

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from cathsense.estimation.friction import (
    STICK,
    CapstanFriction,
    FrictionCompensation,
    FrictionState,
    PullDirection,
    cable_wrap,
    plant_motor_tensions,
    reread_joints,
    stretch_tension,
    unit_policy,
)
from cathsense.robot import load_robot
from cathsense.statics import QuasiStaticModel, driving_moments
from tests.tolerances import EXACT

R1 = load_robot("article-1unit")
R3 = load_robot("article-3unit")
pos = st.floats(0.1, 100.0)
wrap = st.floats(0.0, 3.0)


@seed(9)
@settings(max_examples=50, deadline=None)
@given(pos, wrap, st.floats(-1.0, 1.0))
def test_mu_zero_is_identity(T, theta, rate):
    assert CapstanFriction(0.0).end_tension(np.array(T), np.array(theta), np.array(rate)) == T


@seed(9)
@settings(max_examples=50, deadline=None)
@given(pos, wrap, st.floats(0.0, 1.0))
def test_pull_release_ratio_and_round_trip(T, theta, mu):
    cap = CapstanFriction(mu)
    pull = cap.end_tension(np.array(T), np.array(theta), np.array(1.0))
    release = cap.end_tension(np.array(T), np.array(theta), np.array(-1.0))
    # symmetry: same motor tension, opposite directions differ by exp(2μΘ)
    assert release / pull == pytest.approx(np.exp(2 * mu * theta), rel=EXACT)
    for d in (1.0, -1.0):
        back = cap.motor_tension(cap.end_tension(np.array(T), theta, d), theta, d)
        assert back == pytest.approx(T, rel=EXACT)


def test_stick_returns_centre_and_interval():
    cap = CapstanFriction(0.2, mu_static=0.3, rate_deadband=1e-6)
    T, th = np.array([10.0]), np.array([0.5])
    assert cap.end_tension(T, th, np.array([5e-7]))[0] == 10.0
    h = cap.stick_half_width(T, th)[0]
    # the interval [T e^-μsΘ, T e^μsΘ] lies inside T ± h
    assert 10 * np.exp(0.15) <= 10 + h + EXACT and 10 * np.exp(-0.15) >= 10 - h - EXACT


def test_cable_wrap_sums_proximal_bends():
    q = np.array([[0.3, 0.2], [1.0, 0.4], [2.0, 0.1]])
    w = cable_wrap(R3, q, shaft_wrap_rad=0.5)
    assert w.shape == (3, 3)
    np.testing.assert_allclose(w[:, 0], 0.5 + np.array([0.2, 0.6, 0.7]), atol=EXACT)
    np.testing.assert_allclose(cable_wrap(R3, q, own_fraction=0.5)[:, 1], [0.1, 0.4, 0.65])


@pytest.mark.parametrize(
    "kwargs, field",
    [({"mu": -0.1}, "mu"), ({"mu": 0.2, "mu_static": 0.1}, "mu_static"),
     ({"mu": float("nan")}, "mu")],
)  # fmt: skip
def test_bad_capstan(kwargs, field):
    with pytest.raises(ValueError, match=field):
        CapstanFriction(**kwargs)


def test_bad_compensation_fields():
    with pytest.raises(ValueError, match="shaft_wrap_rad"):
        FrictionCompensation(CapstanFriction(0.1), shaft_wrap_rad=-1.0)
    with pytest.raises(ValueError, match="band_m"):
        FrictionCompensation(CapstanFriction(0.1), band_m=0.0)
    with pytest.raises(ValueError, match="q"):
        cable_wrap(R1, np.zeros((2, 2)))


def test_direction_hysteresis():
    tr = PullDirection((1,), noise_m=1e-6)
    band = np.array([10e-6])
    seq = [0, 5, 12, 20, 18, 14, 9, 4, 4, 30]  # µm: start, commit +, retreat, commit −
    codes = [int(tr.update(np.array([s * 1e-6]), band)[0]) for s in seq]
    # unknown until a band is travelled; sliding +; a retreat inside the band sticks;
    # past the band (20 → 9) the reversal commits; at rest the direction is kept; a jump
    # beyond the band (4 → 30) commits at once
    assert codes == [STICK, STICK, 1, 1, STICK, STICK, -1, -1, -1, 1]
    assert int(tr.reversals[0]) == 2


def _reversal_log(mu):
    """A reversal-heavy single-unit trajectory: β oscillates with growing amplitude."""
    t = np.linspace(0, 6 * np.pi, 400)
    beta = np.radians(35 + (10 + 15 * t / t[-1]) * np.sin(t))
    q = np.stack([np.zeros_like(t), beta], -1)[:, None, :]
    model = QuasiStaticModel(R1, min_tension=5.0)
    T_end = np.stack([model.tensions(x) for x in q])
    T_m, lam = plant_motor_tensions(R1, q, T_end, mu, state0=1.0)
    return q, T_end, T_m, lam


@pytest.mark.parametrize("mu", [0.1, 0.3])
def test_compensation_never_worse_than_none_on_reversals(mu):
    q, T_end, T_m, _ = _reversal_log(mu)
    state = FrictionState(R1, FrictionCompensation(CapstanFriction(mu)))
    for k in range(q.shape[0]):
        out = state.step(q[k], T_m[k])
        # the default noise tolerance (5 µm of pull) lets a reversal start unflagged: still
        # never worse than the uncompensated reading
        assert np.all(np.abs(out.tensions_N - T_end[k]) <= np.abs(T_m[k] - T_end[k]) + 1e-12)


@pytest.mark.parametrize("mu, gain", [(0.1, 0.5), (0.3, 0.95)])
def test_stick_interval_contains_truth_on_reversals(mu, gain):
    q, T_end, T_m, _ = _reversal_log(mu)
    # noise-free pulls: no tolerance needed, so every reversal is flagged from its start
    state = FrictionState(R1, FrictionCompensation(CapstanFriction(mu), noise_m=0.0))
    err_c, err_u, stick = [], [], []
    for k in range(q.shape[0]):
        out = state.step(q[k], T_m[k])
        err_c.append(np.abs(out.tensions_N - T_end[k]).max())
        err_u.append(np.abs(T_m[k] - T_end[k]).max())
        stick.append(out.sticking)
        # the reported interval always contains the truth
        assert np.all(np.abs(out.tensions_N - T_end[k]) <= out.extra_std_N + 1e-9 + 1e-9 * T_end[k])
    err_c, err_u = np.array(err_c), np.array(err_u)
    assert int(state.tracker.reversals.sum()) >= 6  # the trajectory does reverse
    assert np.all(err_c <= err_u + 1e-12)
    assert np.any(stick) and err_c[~np.array(stick)].max() < 1e-9  # sliding: exact
    # the stick band grows with μ·Θ·T: at μ = 0.3 most of this trajectory sticks
    assert err_c.mean() < gain * err_u.mean()


def test_unit_policy_is_all_or_nothing():
    d = np.array([[1, -1, -1], [1, STICK, -1], [STICK, STICK, STICK]], dtype=np.int8)
    d_use, fallback = unit_policy(d)
    assert fallback.tolist() == [False, True, True]
    np.testing.assert_array_equal(d_use, [[1, -1, -1], [STICK] * 3, [STICK] * 3])


def _moment_errors(mu, mu_used):
    """Per sample on the reversal log: driving-moment error uncompensated, with the unit
    policy, and with each cable compensated on its own (the policy it replaces)."""
    q, T_end, T_m, _ = _reversal_log(mu)
    cap = CapstanFriction(mu_used)
    comp = FrictionCompensation(cap, noise_m=0.0)
    state = FrictionState(R1, comp)
    errs = np.zeros((q.shape[0], 3))
    mixed = 0
    for k in range(q.shape[0]):
        out = state.step(q[k], T_m[k])
        per_cable = cap.end_tension(T_m[k], comp.wrap(R1, q[k]), out.direction.astype(float))
        M = driving_moments(R1, T_end[k])
        for j, T in enumerate((T_m[k], out.tensions_N, per_cable)):
            errs[k, j] = np.linalg.norm(driving_moments(R1, T) - M)
        assert out.fallback is not None
        mixed += bool(np.any(out.fallback & np.any(out.direction != STICK, axis=-1)))
    return errs, mixed


@pytest.mark.parametrize("mu", [0.1, 0.2, 0.3])
@pytest.mark.parametrize("factor", [0.5, 1.3, 1.6])
def test_wrong_mu_never_worse_than_none(mu, factor):
    """A μ off by −50 … +60 %: the moment is never worse than uncompensated, also while only
    part of a unit's cables stick (the unit is then read uncompensated)."""
    errs, mixed = _moment_errors(mu, factor * mu)
    assert mixed > 0  # the trajectory has partly stuck units
    assert np.all(errs[:, 1] <= errs[:, 0] * (1 + 1e-9) + 1e-12)


def test_partly_compensated_unit_can_be_worse_than_none():
    """Why the unit policy: compensating the sliding cables of a partly stuck unit with a
    wrong μ reads a worse moment than no compensation (here up to several times)."""
    errs, _ = _moment_errors(0.3, 0.15)
    assert np.any(errs[:, 2] > 1.5 * errs[:, 0])


REREAD_COMMON_MODE_RAD = 5e-6


def test_reread_joints_matches_rereading_the_motor_angles():
    from cathsense.kinematics import joints_from_motor_angles, motor_angles

    rng = np.random.default_rng(2)
    q = np.stack([rng.uniform(-3, 3, (20, 3)), rng.uniform(0.1, 0.8, (20, 3))], -1)
    T_m = rng.uniform(3, 20, (20, 3, 3))
    T_e = T_m * rng.uniform(0.8, 1.2, T_m.shape)
    theta = motor_angles(R3, q, T_m) + rng.normal(0, 1e-3, T_m.shape)  # any motor angles
    q_m = joints_from_motor_angles(R3, theta, T_m)
    # exact but for the motor angles' common mode, which the joint reading drops and which
    # enters the stretch only as common mode × ΔT/EA: the 1e-3 rad motor noise here is a
    # 5 µm common mode, × ΔT/EA ≈ 1e-3, over r = 2.5 mm: ~2e-6 rad
    np.testing.assert_allclose(
        reread_joints(R3, q_m, T_m, T_e),
        joints_from_motor_angles(R3, theta, stretch_tension(R3, T_m, T_e)),
        atol=REREAD_COMMON_MODE_RAD,
    )


def test_stretch_tension_rereads_q_on_the_friction_plant():
    """The reference plant's cable stretches at T_motor outside, T_end inside: q read from the
    motor angles with stretch_tension is much closer to the solved shape than with T_motor."""
    from cathsense.kinematics import joints_from_motor_angles
    from cathsense.sim import SimOptions, Simulator

    T = np.array([[3.0, 5.0, 7.0]])
    np.testing.assert_allclose(stretch_tension(R1, T, T), T, rtol=EXACT)
    sim = Simulator(R1, SimOptions(friction_mu_static=0.2, friction_mu_kinetic=0.2))
    prev = None
    for a in (0.6, 0.9, 1.2):  # reeling cable 1 in: it slides towards its motor
        th = np.array([[a, 0.1, 0.1]])
        res = sim.solve_motors(th, previous=prev)
        prev = res.friction
    assert prev is not None and prev.mode[0, 0] == 1
    T_m, T_e = prev.tension_motor_N, res.tensions_N
    err_motor = abs(joints_from_motor_angles(R1, th, T_m)[0, 1] - res.q[0, 1])
    err_both = abs(
        joints_from_motor_angles(R1, th, stretch_tension(R1, T_m, T_e))[0, 1] - res.q[0, 1]
    )
    assert err_both < 0.4 * err_motor
