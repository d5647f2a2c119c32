"""Capstan friction in the motors hold: hysteresis exp(±μΘ), stick band, μ = 0 exact."""

from __future__ import annotations

import numpy as np
import pytest

from cathsense.kinematics import cable_pulls
from cathsense.robot import Robot
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.sim.friction import wrap_angles
from cathsense.sim.results import FrictionState
from tests.tolerances import EXACT, SOLVER

MU = 0.2
OPT = SimOptions(friction_mu_static=MU, friction_mu_kinetic=MU, shaft_wrap_rad=0.5)


def motors(a: float) -> np.ndarray:
    return np.array([[a, 0.2, 0.2]])


def sweep(sim: Simulator, angles: list[float]) -> list[FrictionState]:
    prev = None
    out = []
    for a in angles:
        res = sim.solve_motors(motors(a), previous=prev)
        assert res.friction is not None
        prev = res.friction
        out.append(prev)
    return out


def test_pulling_and_releasing_follow_the_capstan_ratios(robot1: Robot) -> None:
    states = sweep(Simulator(robot1, OPT), [1.0, 1.3, 1.0])
    pull, release = states[0], states[2]
    assert pull.mode[0, 0] == 1 and release.mode[0, 0] == -1
    for st, sign in ((pull, -1.0), (release, 1.0)):
        ratio = st.tension_end_N[0, 0] / st.tension_motor_N[0, 0]
        assert ratio == pytest.approx(np.exp(sign * MU * st.wrap_rad[0, 0]), rel=SOLVER)
    # the wrap angle is the shaft's plus the unit's bend, as solved
    res = Simulator(robot1, OPT).solve_motors(motors(1.0))
    assert res.friction is not None
    assert np.allclose(res.friction.wrap_rad, wrap_angles(res.q, 0.5), atol=EXACT)


def test_small_reversal_sticks_inside_the_band(robot1: Robot) -> None:
    states = sweep(Simulator(robot1, OPT), [1.2, 1.19])
    held, stuck = states
    assert stuck.mode[0, 0] == 0
    assert stuck.tension_end_N[0, 0] == pytest.approx(held.tension_end_N[0, 0], rel=SOLVER)
    lo = stuck.tension_motor_N[0, 0] * np.exp(-MU * stuck.wrap_rad[0, 0])
    hi = stuck.tension_motor_N[0, 0] * np.exp(MU * stuck.wrap_rad[0, 0])
    assert lo < stuck.tension_end_N[0, 0] < hi
    assert stuck.tension_motor_N[0, 0] < held.tension_motor_N[0, 0]


def test_zero_friction_reproduces_the_frictionless_plant(robot3: Robot) -> None:
    th = np.array([[1.0, 0.2, 0.3], [0.3, 0.9, 0.2], [0.2, 0.3, 0.7]])
    plain = Simulator(robot3).solve_motors(th)
    zero = Simulator(robot3, SimOptions(shaft_wrap_rad=0.7)).solve_motors(th)
    assert np.array_equal(plain.tensions_N, zero.tensions_N)
    assert np.array_equal(plain.positions_m, zero.positions_m)
    assert plain.friction is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"friction_mu_static": -0.1}, "friction_mu_static"),
        ({"friction_mu_static": 0.1, "friction_mu_kinetic": 0.2}, "friction_mu_kinetic"),
        ({"shaft_wrap_rad": float("nan")}, "shaft_wrap_rad"),
    ],
)
def test_bad_friction_options_are_named(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SimOptions(**kwargs)  # type: ignore[arg-type]


def test_growing_contact_load_draws_the_outer_cables_in(robot1: Robot) -> None:
    """Motors held, a growing load bends the unit further: the outer cables are pulled into the
    robot (their geometric pull falls, slip > 0) while their end tension rises. They stick,
    then slide away from the motor (T_end = T_motor·e^(+μΘ) > T_motor); never 'towards'."""
    sim = Simulator(robot1, SimOptions(friction_mu_static=MU, friction_mu_kinetic=MU))
    th = np.array([[0.5, 0.1, 0.1]])
    res = sim.solve_motors(th)  # just reeled in: all sliding towards the motors
    assert res.friction is not None
    prev: FrictionState = res.friction
    q0 = res.q
    d = np.array([np.cos(q0[0, 0]), np.sin(q0[0, 0]), 0.0])  # the bending direction
    for F in (0.75, 1.5, 2.25, 3.0):
        res = sim.solve_motors(th, loads=(PointLoad(0, 1.0, force=F * d),), previous=prev)
        st = res.friction
        assert st is not None
        assert np.all(st.tension_end_N[0, 1:] > prev.tension_end_N[0, 1:])  # rising end tension
        # the label agrees with the slip: sliding cables slip their way, stuck ones not at all
        assert np.all(st.mode * st.slip_m <= 0.0)
        # stuck means no slip: the solved path and end tension keep λ = ℓ_in/(1 + T/EA)
        lam = res.cable_path_m / (1.0 + res.tensions_N / robot1.cables.axial_stiffness)
        stuck = st.mode == 0
        assert lam[stuck] == pytest.approx(prev.unstretched_inside_m[stuck], rel=SOLVER)
        prev = st
    assert res.q[0, 1] > q0[0, 1]
    assert np.all(cable_pulls(robot1, res.q)[0, 1:] < cable_pulls(robot1, q0)[0, 1:])
    assert np.all(prev.mode[0, 1:] == -1) and np.all(prev.slip_m[0, 1:] > 0.0)
    ratio = prev.tension_end_N[0, 1:] / prev.tension_motor_N[0, 1:]
    assert np.all(ratio > 1.0)
    assert ratio == pytest.approx(np.exp(MU * prev.wrap_rad[0, 1:]), rel=SOLVER)
    assert prev.mode[0, 0] == 1  # the inner cable keeps sliding towards its motor
