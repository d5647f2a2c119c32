"""Inverse kinematics: reachable targets, β = 0, unreachable targets, joint limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cathsense.kinematics import forward, inverse, tip_pose
from cathsense.robot import Robot, load_robot
from tests.tolerances import EXACT, IK_POS_M

ROBOT3 = load_robot("article-3unit")
ROBOT1 = load_robot("article-1unit")
L = ROBOT1.units[0].length


def _q_strategy(robot: Robot) -> st.SearchStrategy[np.ndarray]:
    n = robot.n_units
    bmax = float(robot.beta_max.min())
    return st.tuples(
        arrays(np.float64, (n,), elements=st.floats(-math.pi, math.pi)),
        arrays(np.float64, (n,), elements=st.one_of(st.floats(0.0, bmax), st.just(0.0))),
    ).map(lambda ab: np.stack(ab, axis=-1))


def _within_limits(robot: Robot, q: np.ndarray) -> bool:
    return bool(np.all(q[..., 1] >= 0.0) and np.all(q[..., 1] <= robot.beta_max + EXACT))


@pytest.mark.parametrize("robot", [ROBOT3, ROBOT1], ids=lambda r: r.name)
def test_ik_of_fk_reproduces_the_tip(robot: Robot) -> None:
    @settings(derandomize=True, max_examples=25, deadline=None)
    @given(q=_q_strategy(robot))
    def check(q: np.ndarray) -> None:
        target = tip_pose(robot, q)[:3, 3]
        res = inverse(robot, target)
        assert bool(res.reached), (q, res)
        assert _within_limits(robot, res.q)
        # checked through FK, not by trusting the reported residual
        reached_tip = tip_pose(robot, res.q)[:3, 3]
        assert np.linalg.norm(reached_tip - target) <= IK_POS_M
        assert float(res.residual_m) == pytest.approx(
            float(np.linalg.norm(reached_tip - target)), abs=1e-12
        )

    check()


@settings(derandomize=True, max_examples=20, deadline=None)
@given(q=_q_strategy(ROBOT3))
def test_ik_with_direction_reproduces_position_and_axis(q: np.ndarray) -> None:
    T = tip_pose(ROBOT3, q)
    res = inverse(ROBOT3, T[:3, 3], direction=3.0 * T[:3, 2])  # any length
    assert bool(res.reached)
    T_ik = tip_pose(ROBOT3, res.q)
    assert np.linalg.norm(T_ik[:3, 3] - T[:3, 3]) <= IK_POS_M
    # residual weights the axis error by the robot length (m/rad)
    assert np.linalg.norm(T_ik[:3, 2] - T[:3, 2]) <= IK_POS_M / ROBOT3.total_length * 1.01
    assert _within_limits(ROBOT3, res.q)


def test_batched_ik() -> None:
    rng = np.random.default_rng(8)
    q = np.stack([rng.uniform(-3, 3, (4, 2, 3)), rng.uniform(0, 1.4, (4, 2, 3))], axis=-1)
    targets = forward(ROBOT3, q)[..., -1, :3, 3]
    res = inverse(ROBOT3, targets)
    assert res.q.shape == (4, 2, 3, 2)
    assert res.reached.shape == res.residual_m.shape == (4, 2)
    assert bool(np.all(res.reached))
    err = np.linalg.norm(forward(ROBOT3, res.q)[..., -1, :3, 3] - targets, axis=-1)
    assert float(err.max()) <= IK_POS_M


def test_straight_target_converges() -> None:
    target = [0.0, 0.0, ROBOT3.total_length]
    res = inverse(ROBOT3, target)
    assert bool(res.reached)
    assert np.all(np.isfinite(res.q))
    assert np.linalg.norm(tip_pose(ROBOT3, res.q)[:3, 3] - target) <= IK_POS_M


def test_straight_target_from_straight_start() -> None:
    """Exactly at β = 0 (α undefined): no NaN, already converged."""
    target = [0.0, 0.0, ROBOT3.total_length]
    res = inverse(ROBOT3, target, q0=np.zeros((3, 2)))
    assert bool(res.reached)
    assert float(res.residual_m) <= IK_POS_M
    np.testing.assert_allclose(res.q[:, 1], 0.0, atol=1e-9)


@pytest.mark.parametrize("offset_m", [1e-9, 1e-6, 1e-4])
def test_near_straight_targets_converge(offset_m: float) -> None:
    """Targets just off the straight tip, where β is tiny and α is ill-defined."""
    q = np.array([[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
    # the tip of a single tiny bend of unit 3, so the target is certainly reachable
    beta = 2 * offset_m / L
    q[2] = [0.8, beta]
    target = tip_pose(ROBOT3, q)[:3, 3]
    res = inverse(ROBOT3, target)
    assert bool(res.reached)
    assert np.all(np.isfinite(res.q))
    assert np.linalg.norm(tip_pose(ROBOT3, res.q)[:3, 3] - target) <= IK_POS_M


def test_unreachable_target_reports_residual() -> None:
    """Beyond the robot's length along its axis: the best tip is the straight one."""
    target = np.array([0.0, 0.0, 0.2])
    res = inverse(ROBOT3, target)
    assert not bool(res.reached)
    gap = 0.2 - ROBOT3.total_length  # every tip lies within the total length of the base
    assert float(res.residual_m) >= gap - EXACT
    assert float(res.residual_m) <= gap + IK_POS_M
    tip = tip_pose(ROBOT3, res.q)[:3, 3]
    assert float(res.residual_m) == pytest.approx(float(np.linalg.norm(tip - target)), abs=1e-12)
    assert _within_limits(ROBOT3, res.q)


def test_joint_limit_is_respected() -> None:
    """The tip of an arc bent past β_max is unreachable; IK stops at the limit."""
    beta = math.radians(135.0)
    target = L / beta * np.array([1 - math.cos(beta), 0.0, math.sin(beta)])
    res = inverse(ROBOT1, target)
    assert not bool(res.reached)
    assert float(res.q[0, 1]) <= ROBOT1.beta_max[0] + EXACT
    assert float(res.q[0, 1]) == pytest.approx(ROBOT1.beta_max[0], abs=1e-6)
    assert float(res.residual_m) > 1e-3


def test_bad_target_is_rejected() -> None:
    with pytest.raises(ValueError, match="target_m"):
        inverse(ROBOT3, [0.0, math.nan, 0.1])
    with pytest.raises(ValueError, match="direction"):
        inverse(ROBOT3, [0.0, 0.0, 0.1], direction=[0.0, 0.0, 0.0])


def test_ik_reaches_a_target_with_units_on_their_joint_limits():
    """Regression: two units folded to 89.5° (β_max 90°), the third straight — the
    projected step alone stalls on the limit; the active-set step moves along it."""
    robot = load_robot("article-3unit")
    q = np.array([[0.0, 1.5625], [0.0, 1.5625], [0.0, 0.0]])
    target = tip_pose(robot, q)[:3, 3]
    res = inverse(robot, target)
    assert bool(res.reached) and float(res.residual_m) <= IK_POS_M
    assert np.all(res.q[:, 1] <= robot.beta_max + 1e-12)
