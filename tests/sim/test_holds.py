"""Holds: joints round trip, motors round trip, loads' ground truth, obstacles, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cathsense.robot import Robot
from cathsense.sim import (
    ConvergenceError,
    ImpossibleRequestError,
    Plane,
    PointLoad,
    SimOptions,
    SimResult,
    Simulator,
)
from tests.tolerances import SOLVER

Q3 = np.radians([[0.0, 30.0], [45.0, 20.0], [90.0, 40.0]])
LOADS = (
    PointLoad(2, 0.5, force=np.array([0.0, 0.2, 0.05])),
    PointLoad(1, 1.0, moment=np.array([0.0, 0.0, 1e-3]), frame="local"),
)


def uv(q: np.ndarray) -> np.ndarray:
    return q[:, 1:2] * np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], axis=1)


def test_joints_hold_reproduces_q_and_tensions_round_trip(robot3: Robot) -> None:
    sim = Simulator(robot3)
    res = sim.solve_joints(Q3, LOADS)
    assert np.max(np.abs(uv(res.q) - uv(Q3))) < SOLVER
    assert res.tensions_N.min(axis=1) == pytest.approx(robot3.cables.min_tension, abs=1e-12)
    back = Simulator(robot3).solve_tensions(res.tensions_N, LOADS)
    assert np.max(np.abs(back.positions_m - res.positions_m)) < SOLVER * robot3.total_length
    assert np.max(np.abs(uv(back.q) - uv(Q3))) < SOLVER


def _held_by_motors(sim: Simulator, robot: Robot) -> tuple[SimResult, np.ndarray]:
    """A tensions-hold solution under LOADS and the motor angles (N, 3) that hold it: each
    cable's unstretched length from its path and tension (Hooke), reeled in from free."""
    ref = sim.solve_tensions(np.array([[3.0, 1.0, 1.0], [1.0, 2.5, 1.0], [1.0, 1.0, 2.0]]), LOADS)
    cab = robot.cables
    free = (
        cab.axial_stiffness
        * (cab.routed_length + ref.cable_path_m)
        / (ref.tensions_N + cab.axial_stiffness)
    )
    return ref, (sim.kp.free_length - free) / robot.actuation.pull_per_rad


def test_motors_hold_round_trip(robot3: Robot) -> None:
    sim = Simulator(robot3)
    ref, theta = _held_by_motors(sim, robot3)
    res = sim.solve_motors(theta, LOADS)
    assert np.max(np.abs(res.tensions_N - ref.tensions_N)) < 1e-7
    assert np.max(np.abs(res.positions_m - ref.positions_m)) < SOLVER * robot3.total_length


def test_load_torques_are_the_moments_about_unit_bases(robot3: Robot) -> None:
    res = Simulator(robot3).solve_joints(Q3, LOADS)
    base = Simulator(robot3).solve_joints(Q3, LOADS[:1])
    rep = base.loads[0]
    for i in range(3):
        o, R = base.T_0_i[i, :3, 3], base.T_0_i[i, :3, :3]
        tau = np.cross(rep.point_m - o, rep.force_N)
        assert np.allclose(rep.torque_about_unit_base_Nm[i], tau, atol=1e-15)
        assert np.allclose(rep.torque_about_unit_base_local_Nm[i], R.T @ tau, atol=1e-15)
    # base reaction balances all loads (composite equilibrium)
    assert res.loads[1].force_N == pytest.approx(np.zeros(3))
    assert np.linalg.norm(res.loads[1].moment_Nm) == pytest.approx(1e-3)


def test_plane_contact_balances_tip_push(robot1: Robot) -> None:
    sim = Simulator(robot1, SimOptions(steps_per_unit=64))
    a = 0.5 * robot1.units[0].backbone_diameter
    wall = Plane(point=np.array([0.5e-3 + a, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]))
    push = (PointLoad(0, 1.0, force=np.array([0.2, 0.0, 0.0])),)
    free = sim.solve_tensions(np.zeros((1, 3)), push)
    res = sim.solve_tensions(np.zeros((1, 3)), push, obstacles=(wall,))
    c = res.contacts[0]
    assert c.in_contact and not free.positions_m[:, 0].max() < 0.5e-3
    assert c.total_force_N[0] < 0 and res.tip_position_m[0] < free.tip_position_m[0]
    # the base reaction balances the push and the wall (trapezoid sum of the contact density)
    assert res.force_N[0, 0] == pytest.approx(0.2 + c.total_force_N[0], rel=1e-2)


def test_beta_beyond_limit_is_impossible(robot3: Robot) -> None:
    q = Q3.copy()
    q[1, 1] = robot3.beta_max[1] + 0.01
    with pytest.raises(ImpossibleRequestError, match="unit 2 beta"):
        Simulator(robot3).solve_joints(q)


def test_negative_tension_needed_is_impossible(robot3: Robot) -> None:
    with pytest.raises(ImpossibleRequestError, match="negative tension"):
        Simulator(robot3).solve_joints(Q3, common_mode_N=np.array([1.0, 1.0, 1.0]))


def test_negative_given_tension_is_rejected(robot3: Robot) -> None:
    with pytest.raises(ImpossibleRequestError, match=r"tensions_N\[1\]\[2\]"):
        Simulator(robot3).solve_tensions(np.array([[1.0, 1, 1], [1, 1, -0.1], [1, 1, 1]]))


def test_slack_motor_cable_is_impossible(robot3: Robot) -> None:
    with pytest.raises(ImpossibleRequestError, match="slack"):
        Simulator(robot3).solve_motors(np.full((3, 3), 0.01) * np.array([1.0, -1.0, 1.0]))


def test_slack_cable_carries_no_tension_where_allowed(robot3: Robot) -> None:
    """allow_slack: a let-out cable goes slack. Checked against the tensions hold (an
    independent path): the same tensions give the same shape, and letting the slack
    cable out further changes nothing."""
    sim = Simulator(robot3)
    _, theta = _held_by_motors(sim, robot3)
    theta[1, 1] -= 0.05  # 0.25 mm let out: far more than its 1 N of stretch
    with pytest.raises(ImpossibleRequestError, match="slack"):
        Simulator(robot3).solve_motors(theta, LOADS)
    res = sim.solve_motors(theta, LOADS, allow_slack=True)
    assert res.tensions_N[1, 1] == 0.0
    assert np.all(res.tensions_N >= 0.0)
    back = Simulator(robot3).solve_tensions(res.tensions_N, LOADS)
    assert np.max(np.abs(back.positions_m - res.positions_m)) < 1e-6 * robot3.total_length
    theta[1, 1] -= 0.05
    more = sim.solve_motors(theta, LOADS, allow_slack=True)
    assert np.max(np.abs(more.tensions_N - res.tensions_N)) < 1e-5


def test_non_convergence_raises_with_residual_and_iterations(robot3: Robot) -> None:
    sim = Simulator(robot3, SimOptions(max_iter=1))
    with pytest.raises(ConvergenceError) as err:
        sim.solve_joints(np.radians([[0.0, 80.0], [120.0, 80.0], [240.0, 80.0]]), LOADS)
    assert err.value.iterations >= 1 and math.isfinite(err.value.residual)
    assert "did not converge" in str(err.value)


def test_bad_load_fields_are_named() -> None:
    with pytest.raises(ValueError, match=r"load\.sigma"):
        PointLoad(0, 1.5)
    with pytest.raises(ValueError, match=r"load\.force"):
        PointLoad(0, 0.5, force=np.array([1.0, 2.0]))
