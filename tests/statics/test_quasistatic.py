"""Quasi-static model against closed forms (PHYSICS.md §4)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.kinematics import forward
from cathsense.robot import load_robot
from cathsense.statics import (
    PointLoad,
    QuasiStaticModel,
    driving_moments,
    handed_wrenches,
    joints_from_tensions,
    load_moments,
    tensions_from_moments,
)
from tests.tolerances import EXACT, SOLVER

R3 = load_robot("article-3unit")


def test_free_space_single_unit_closed_form():
    r = load_robot("article-1unit")
    alpha, beta = 0.4, 0.9
    M = QuasiStaticModel(r).moments(np.array([[alpha, beta]]))
    K, L = r.bending_stiffness[0], r.lengths[0]
    np.testing.assert_allclose(
        M[0], K * beta / L * np.array([-np.sin(alpha), np.cos(alpha)]), rtol=EXACT
    )


def test_pretension_policy_and_tension_inverse():
    q = np.array([[0.3, 0.5], [1.0, 0.2], [-2.0, 0.7]])
    model = QuasiStaticModel(R3)
    T = model.tensions(q)
    np.testing.assert_allclose(T.min(axis=1), R3.cables.min_tension, rtol=EXACT)
    np.testing.assert_allclose(driving_moments(R3, T), model.moments(q), atol=EXACT)


@settings(derandomize=True, max_examples=50)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.lists(st.floats(0.0, 1.5), min_size=3, max_size=3),
)
def test_forward_direction_round_trip(alphas, betas):
    q = np.stack([alphas, betas], axis=-1)
    T = QuasiStaticModel(R3).tensions(q)
    q2 = joints_from_tensions(R3, T)
    uv = lambda x: np.stack([x[:, 1] * np.cos(x[:, 0]), x[:, 1] * np.sin(x[:, 0])], -1)  # noqa: E731
    np.testing.assert_allclose(uv(q2), uv(q), atol=1e-12)


def test_straight_robot_point_force_closed_form():
    """Straight robot, force ⟂ backbone at σ of unit c: mean lever arms in closed form."""
    q = np.zeros((3, 2))
    L = R3.lengths
    F = np.array([2.0, 0.0, 0.0])
    for c in range(3):
        for sigma in (0.3, 1.0):
            Q = load_moments(R3, q, [PointLoad(c, sigma, force=F)])
            z_c = L[:c].sum() + sigma * L[c]
            expect = np.zeros((3, 2))
            for i in range(c):
                expect[i, 1] = F[0] * (z_c - (L[:i].sum() + L[i] / 2))  # e_z × e_x = e_y
            expect[c, 1] = F[0] * (sigma * L[c]) ** 2 / (2 * L[c])
            np.testing.assert_allclose(Q, expect, atol=SOLVER * F[0] * L.sum())
            Qb = load_moments(R3, q, [PointLoad(c, sigma, force=F)], form="base")
            base = np.zeros((3, 2))
            for i in range(c + 1):
                base[i, 1] = F[0] * (z_c - L[:i].sum())
            np.testing.assert_allclose(Qb, base, atol=SOLVER * F[0] * L.sum())


def test_mean_and_base_forms_agree_for_end_moment_about_bending_axis():
    r = load_robot("article-1unit")
    alpha, beta = 0.8, 1.1
    q = np.array([[alpha, beta]])
    axis = np.array([-np.sin(alpha), np.cos(alpha), 0.0])
    ld = [PointLoad(0, 1.0, moment=0.02 * axis)]
    np.testing.assert_allclose(
        load_moments(r, q, ld), load_moments(r, q, ld, form="base"), atol=EXACT
    )
    np.testing.assert_allclose(load_moments(r, q, ld)[0], 0.02 * axis[:2], atol=EXACT)


def test_handed_wrench_free_space():
    q = np.array([[0.3, 0.5], [1.0, 0.2], [-2.0, 0.7]])
    T = QuasiStaticModel(R3).tensions(q)
    force, moment = handed_wrenches(R3, q, T)
    S = np.flip(np.cumsum(np.flip(driving_moments(R3, T), 0), 0), 0)
    for i in range(3):
        np.testing.assert_allclose(force[i], [0, 0, T[i:].sum()], atol=EXACT * 100)
        np.testing.assert_allclose(moment[i, :2], -S[i], atol=EXACT)


def test_handed_wrench_carries_external_load():
    q = np.array([[0.3, 0.5], [1.0, 0.2], [-2.0, 0.7]])
    F = np.array([0.1, -0.2, 0.3])
    T = QuasiStaticModel(R3).tensions(q)
    f0, _ = handed_wrenches(R3, q, T, [PointLoad(2, 0.5, force=F)])
    f_free, _ = handed_wrenches(R3, q, T)
    R_0_1 = forward(R3, q)[1, :3, :3]
    np.testing.assert_allclose(f0[1] - f_free[1], -R_0_1.T @ F, atol=EXACT)


def test_tensions_from_moments_min_tension_override():
    M = np.array([[0.01, -0.02]])
    r = load_robot("article-1unit")
    T = tensions_from_moments(r, M, min_tension=2.0)
    assert np.isclose(T.min(), 2.0)
    np.testing.assert_allclose(driving_moments(r, T), M, atol=EXACT)
