"""Forward kinematics against analytic cases (PHYSICS.md §2, article eqs. 1–2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.kinematics import (
    arc_points,
    backbone_points,
    forward,
    forward_uv,
    joints_from_rotation,
    q_from_uv,
    tip_pose,
    unit_transform,
    uv_from_q,
)
from cathsense.robot import Robot, load_robot
from tests.tolerances import EXACT

ROBOT3 = load_robot("article-3unit")
ROBOT1 = load_robot("article-1unit")
L = ROBOT1.units[0].length


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def Ry(b: float) -> np.ndarray:
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def eq1(alpha: float, beta: float, length: float) -> np.ndarray:
    """PHYSICS.md eq. 1 as printed (β > 0): R = Rz(α)Ry(β)Rz(−α), p = (L/β)(…)."""
    T = np.eye(4)
    T[:3, :3] = Rz(alpha) @ Ry(beta) @ Rz(-alpha)
    T[:3, 3] = (length / beta) * np.array(
        [
            (1 - math.cos(beta)) * math.cos(alpha),
            (1 - math.cos(beta)) * math.sin(alpha),
            math.sin(beta),
        ]
    )
    return T


def eq1_longdouble(alpha: float, beta: float, length: float) -> np.ndarray:
    """Eq. 1 in extended precision, with 1 − cos β = 2 sin²(β/2) to avoid cancellation."""
    a, b, Ll = np.longdouble(alpha), np.longdouble(beta), np.longdouble(length)
    one_m_cos = 2 * np.sin(b / 2) ** 2
    ca, sa, sb, cb = np.cos(a), np.sin(a), np.sin(b), 1 - one_m_cos
    # R = I + sin β [k]× + (1 − cos β)[k]×², k = (−sin α, cos α, 0)
    K = np.array([[0, 0, ca], [0, 0, sa], [-ca, -sa, 0]], dtype=np.longdouble)
    R = np.eye(3, dtype=np.longdouble) + sb * K + one_m_cos * (K @ K)
    assert abs(R[2, 2] - cb) < 1e-18
    T = np.eye(4, dtype=np.longdouble)
    T[:3, :3] = R
    T[:3, 3] = (Ll / b) * np.array([one_m_cos * ca, one_m_cos * sa, sb])
    return T


def test_single_unit_quarter_circle() -> None:
    T = tip_pose(ROBOT1, [[0.0, math.pi / 2]])
    np.testing.assert_allclose(T[:3, 3], [2 * L / math.pi, 0.0, 2 * L / math.pi], atol=EXACT * L)
    # z rotated onto +x, x onto −z, y unchanged
    np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=EXACT)
    np.testing.assert_allclose(T[:3, 0], [0.0, 0.0, -1.0], atol=EXACT)
    np.testing.assert_allclose(T[:3, 1], [0.0, 1.0, 0.0], atol=EXACT)
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_straight_is_exact() -> None:
    T = forward(ROBOT3, np.zeros((3, 2)))
    for i in range(4):
        np.testing.assert_array_equal(T[i, :3, :3], np.eye(3))
        np.testing.assert_array_equal(T[i, :3, 3], [0.0, 0.0, i * L])


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    alpha=st.floats(-math.pi, math.pi),
    beta=st.floats(0.05, math.pi / 2),
)
def test_single_unit_matches_eq1(alpha: float, beta: float) -> None:
    T = unit_transform([alpha, beta], L)
    ref = eq1(alpha, beta, L)
    np.testing.assert_allclose(T[:3, :3], ref[:3, :3], atol=EXACT)
    np.testing.assert_allclose(T[:3, 3], ref[:3, 3], atol=EXACT * L)


@pytest.mark.parametrize("beta", [1e-9, 1e-6, 1e-4, 1e-2, 0.1 * (1 - 1e-9), 0.1 * (1 + 1e-9)])
@pytest.mark.parametrize("alpha", [0.0, 0.7, -2.5])
def test_small_beta_matches_high_precision(alpha: float, beta: float) -> None:
    """Near β = 0 (and across the series/closed-form switch at β = 0.1) to 1e-12 relative."""
    T = unit_transform([alpha, beta], L)
    ref = eq1_longdouble(alpha, beta, L).astype(float)
    np.testing.assert_allclose(T[:3, :3], ref[:3, :3], rtol=0, atol=EXACT * beta)
    np.testing.assert_allclose(T[:3, 3], ref[:3, 3], rtol=0, atol=EXACT * L * beta)
    # the lateral position (∝ β) is itself right to 1e-12 relative, not just absolutely
    lateral, lateral_ref = np.hypot(*T[:2, 3]), np.hypot(*ref[:2, 3])
    assert abs(lateral - lateral_ref) <= EXACT * lateral_ref


@pytest.mark.parametrize("beta", [1e-9, 1e-6, 1e-4])
def test_small_beta_continuous_with_limit(beta: float) -> None:
    """T(β) − T(0) equals its first-order term up to O(β²): no jump at the limit."""
    alpha = 0.3
    T = unit_transform([alpha, beta], L)
    T0 = unit_transform([alpha, 0.0], L)
    k = np.array([-math.sin(alpha), math.cos(alpha), 0.0])
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    first_R = beta * K
    first_p = L * beta / 2 * np.array([math.cos(alpha), math.sin(alpha), 0.0])
    assert np.abs(T[:3, :3] - T0[:3, :3] - first_R).max() <= beta**2
    assert np.abs(T[:3, 3] - T0[:3, 3] - first_p).max() <= L * beta**2
    assert np.abs(T[:3, :3] - T0[:3, :3]).max() <= 1.01 * beta


def test_two_equal_coplanar_units_form_one_arc() -> None:
    robot2 = _two_unit_robot()
    beta = 0.6
    T = tip_pose(robot2, [[0.0, beta], [0.0, beta]])
    # one arc of length 2L bent by 2β
    np.testing.assert_allclose(T, eq1(0.0, 2 * beta, 2 * L), atol=EXACT * L)


def test_three_units_in_a_plane_sum_their_bend_angles() -> None:
    a = 1.1
    betas = [0.2, 0.5, 0.35]
    T = forward(ROBOT3, [[a, b] for b in betas])
    total = 0.0
    p = np.zeros(3)
    for i, b in enumerate(betas):
        # unit i's arc starts at p, tangent rotated by the bends so far, all in one plane
        p = p + Rz(a) @ Ry(total) @ Rz(-a) @ eq1(a, b, L)[:3, 3]
        total += b
        np.testing.assert_allclose(T[i + 1, :3, :3], Rz(a) @ Ry(total) @ Rz(-a), atol=EXACT)
        np.testing.assert_allclose(T[i + 1, :3, 3], p, atol=EXACT * L)


def test_three_units_30deg_each_make_a_quarter_circle() -> None:
    T = tip_pose(ROBOT3, [[0.0, math.pi / 6]] * 3)
    np.testing.assert_allclose(T[:3, 3], [6 * L / math.pi, 0.0, 6 * L / math.pi], atol=EXACT * L)


def test_s_bend_returns_parallel() -> None:
    """Bending back by the same angle (α + π) restores the base direction."""
    robot2 = _two_unit_robot()
    beta = 0.8
    T = tip_pose(robot2, [[0.4, beta], [0.4 + math.pi, beta]])
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=EXACT)
    r = 2 * L / beta * (1 - math.cos(beta))
    np.testing.assert_allclose(
        T[:3, 3], [r * math.cos(0.4), r * math.sin(0.4), 2 * L / beta * math.sin(beta)], atol=EXACT
    )


def _random_q(rng: np.random.Generator, robot: Robot, shape: tuple[int, ...]) -> np.ndarray:
    a = rng.uniform(-math.pi, math.pi, (*shape, robot.n_units))
    b = rng.uniform(0.0, 1.0, (*shape, robot.n_units)) * robot.beta_max
    return np.stack([a, b], axis=-1)


def test_batched_equals_per_sample() -> None:
    rng = np.random.default_rng(7)
    q = _random_q(rng, ROBOT3, (4, 5))
    q[0, 0, 1, 1] = 0.0  # a straight unit in the batch
    T = forward(ROBOT3, q)
    assert T.shape == (4, 5, 4, 4, 4)
    for idx in np.ndindex(4, 5):
        np.testing.assert_array_equal(T[idx], forward(ROBOT3, q[idx]))
    np.testing.assert_allclose(forward_uv(ROBOT3, uv_from_q(q)), T, atol=EXACT)


def test_frames_chain_unit_transforms() -> None:
    rng = np.random.default_rng(3)
    q = _random_q(rng, ROBOT3, ())
    T = forward(ROBOT3, q)
    chained = np.eye(4)
    for i in range(3):
        chained = chained @ unit_transform(q[i], ROBOT3.units[i].length)
        np.testing.assert_allclose(T[i + 1], chained, atol=EXACT)


def test_base_pose_is_applied() -> None:
    T_0 = np.eye(4)
    T_0[:3, :3] = Rz(0.4) @ Ry(0.2)
    T_0[:3, 3] = [0.01, -0.02, 0.03]
    q = _random_q(np.random.default_rng(5), ROBOT3, ())
    np.testing.assert_allclose(forward(ROBOT3, q, T_0), T_0 @ forward(ROBOT3, q), atol=EXACT)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(alpha=st.floats(-math.pi, math.pi), beta=st.floats(1e-6, math.pi / 2))
def test_joints_from_rotation_inverts(alpha: float, beta: float) -> None:
    T = unit_transform([alpha, beta], L)
    a, b = joints_from_rotation(T[:3, :3])
    assert b == pytest.approx(beta, abs=EXACT)
    assert math.remainder(a - alpha, 2 * math.pi) == pytest.approx(0.0, abs=EXACT / beta)


def test_uv_q_round_trip_and_straight_alpha() -> None:
    q = np.array([[0.5, 0.3], [-3.0, 1.2], [2.0, 0.0]])
    back = q_from_uv(uv_from_q(q))
    np.testing.assert_allclose(back[:2], q[:2], atol=EXACT)
    np.testing.assert_array_equal(back[2], [0.0, 0.0])  # α := 0 where β = 0


def test_arc_points_end_on_frames() -> None:
    q = _random_q(np.random.default_rng(11), ROBOT3, ())
    T = forward(ROBOT3, q)
    for i in range(3):
        ends = arc_points(ROBOT3, q, i, [0.0, 1.0])
        np.testing.assert_allclose(ends[0], T[i], atol=EXACT)
        np.testing.assert_allclose(ends[1], T[i + 1], atol=EXACT)


def test_arc_points_lie_on_the_arc() -> None:
    """Sub-arc points are a distance L/β from the arc's centre, tangent ⊥ radius."""
    alpha, beta = 0.9, 1.2
    q = np.array([[alpha, beta]])
    sig = np.linspace(0.0, 1.0, 11)
    P = arc_points(ROBOT1, q, 0, sig)
    radius = L / beta
    centre = radius * np.array([math.cos(alpha), math.sin(alpha), 0.0])
    d = P[:, :3, 3] - centre
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), radius, rtol=EXACT)
    np.testing.assert_allclose(np.einsum("mi,mi->m", d, P[:, :3, 2]), 0.0, atol=EXACT * L)


def test_backbone_points_shape_and_spacing() -> None:
    beta = 0.7
    q = np.array([[0.2, beta], [1.0, beta], [-2.0, beta]])
    n = 10
    pts = backbone_points(ROBOT3, q, samples_per_unit=n)
    assert pts.shape == (3 * n + 1, 3)
    np.testing.assert_array_equal(pts[0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(pts[-1], tip_pose(ROBOT3, q)[:3, 3], atol=EXACT)
    # equal arc steps of a constant-curvature arc have equal chords 2(L/β)·sin(β/(2n))
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(chords, 2 * L / beta * math.sin(beta / (2 * n)), rtol=1e-10)
    batched = backbone_points(ROBOT3, np.stack([q, q]), samples_per_unit=n)
    assert batched.shape == (2, 3 * n + 1, 3)


def test_wrong_shape_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 2\)"):
        forward(ROBOT3, np.zeros((2, 2)))


def _two_unit_robot() -> Robot:
    from dataclasses import replace

    return replace(ROBOT3, name="two", units=ROBOT3.units[:2])
