"""Capstan friction in the motors hold: hysteresis exp(±μΘ), stick band, μ = 0 exact."""

from __future__ import annotations

import numpy as np
import pytest

from cathsense.robot import Robot
from cathsense.sim import SimOptions, Simulator
from cathsense.sim.friction import FrictionState, wrap_angles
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
