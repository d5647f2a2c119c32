"""Driving space (PHYSICS.md §2, article eqs. 3–4): joints ↔ cable pulls ↔ motor angles."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cathsense.kinematics import (
    cable_free_lengths,
    cable_pulls,
    cable_stretch,
    common_mode,
    joints_from_motor_angles,
    joints_from_pulls,
    motor_angles,
    motor_angles_from_pulls,
    pulls_from_motor_angles,
    pulls_from_uv,
    uv_from_pulls,
    uv_from_q,
)
from cathsense.robot import load_robot
from tests.tolerances import EXACT

ROBOT3 = load_robot("article-3unit")
ROBOT1 = load_robot("article-1unit")
R = ROBOT3.units[0].hole_radius


def _pulls_by_the_sum(q: np.ndarray) -> np.ndarray:
    """s_ij = Σ_{k≤i} r_i β_k cos(α_k − φ_ij), written out term by term."""
    s = np.zeros((3, 3))
    for i, unit in enumerate(ROBOT3.units):
        for j, phi in enumerate(unit.hole_angles):
            s[i, j] = sum(
                unit.hole_radius * q[k, 1] * math.cos(q[k, 0] - phi) for k in range(i + 1)
            )
    return s


q_strategy = st.tuples(
    arrays(np.float64, (3,), elements=st.floats(-math.pi, math.pi)),
    arrays(np.float64, (3,), elements=st.one_of(st.floats(0.0, math.pi / 2), st.just(0.0))),
).map(lambda ab: np.stack(ab, axis=-1))

tension_strategy = arrays(np.float64, (3, 3), elements=st.floats(0.0, 20.0))


def test_single_unit_pull_analytic() -> None:
    beta = 0.5
    s = cable_pulls(ROBOT1, [[0.0, beta]])
    # bending towards cable 1 (φ = 0) shortens it by rβ; the others lengthen by rβ/2
    np.testing.assert_allclose(s, [[R * beta, -R * beta / 2, -R * beta / 2]], atol=EXACT * R)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(q=q_strategy)
def test_pulls_match_the_coupled_sum(q: np.ndarray) -> None:
    np.testing.assert_allclose(cable_pulls(ROBOT3, q), _pulls_by_the_sum(q), atol=EXACT * R)


@settings(derandomize=True, max_examples=80, deadline=None)
@given(q=q_strategy)
def test_pulls_round_trip(q: np.ndarray) -> None:
    s = cable_pulls(ROBOT3, q)
    back = joints_from_pulls(ROBOT3, s)
    # compared in (u, v): α is undefined where β = 0
    np.testing.assert_allclose(uv_from_q(back), uv_from_q(q), rtol=0, atol=EXACT)
    np.testing.assert_allclose(common_mode(s), 0.0, atol=EXACT * R)
    np.testing.assert_allclose(pulls_from_uv(ROBOT3, uv_from_pulls(ROBOT3, s)), s, atol=EXACT * R)


@settings(derandomize=True, max_examples=80, deadline=None)
@given(q=q_strategy, tensions=tension_strategy)
def test_motor_angles_round_trip_with_and_without_tensions(
    q: np.ndarray, tensions: np.ndarray
) -> None:
    for T in (None, tensions):
        theta = motor_angles(ROBOT3, q, T)
        assert np.all(np.isfinite(theta))
        back = joints_from_motor_angles(ROBOT3, theta, T)
        np.testing.assert_allclose(uv_from_q(back), uv_from_q(q), rtol=0, atol=EXACT)
        s = cable_pulls(ROBOT3, q)
        np.testing.assert_allclose(
            pulls_from_motor_angles(ROBOT3, motor_angles_from_pulls(ROBOT3, s, T), T),
            s,
            rtol=0,
            atol=EXACT * R,
        )


def test_motor_angle_scale_and_gear_ratio() -> None:
    q = np.array([[0.3, 0.4], [1.0, 0.2], [-1.0, 0.6]])
    s = cable_pulls(ROBOT3, q)
    rho = ROBOT3.actuation.drum_radius
    np.testing.assert_allclose(motor_angles(ROBOT3, q), s / rho, rtol=EXACT)
    geared = replace(ROBOT3, actuation=replace(ROBOT3.actuation, gear_ratio=4.0))
    # G motor turns per drum turn: θ = G·s/ρ
    np.testing.assert_allclose(motor_angles(geared, q), 4.0 * s / rho, rtol=EXACT)


def test_cable_stretch_is_hookean_over_the_routed_length() -> None:
    np.testing.assert_allclose(cable_free_lengths(ROBOT3), [0.19, 0.23, 0.27], rtol=EXACT)
    T = np.full((3, 3), 10.0)
    EA = ROBOT3.cables.youngs_modulus * math.pi / 4 * ROBOT3.cables.diameter**2
    expected = 10.0 * np.array([0.19, 0.23, 0.27])[:, None] / EA * np.ones((1, 3))
    np.testing.assert_allclose(cable_stretch(ROBOT3, T), expected, rtol=EXACT)
    # the motor takes up the stretch of the cable it has not wound: at q = 0 the wound
    # length w satisfies (ℓ_free − w)·(1 + T/EA) = ℓ_free
    q = np.zeros((3, 2))
    e = 10.0 / EA
    wound = np.array([0.19, 0.23, 0.27])[:, None] * e / (1.0 + e) * np.ones((1, 3))
    np.testing.assert_allclose(
        motor_angles(ROBOT3, q, T), wound / ROBOT3.actuation.drum_radius, rtol=EXACT
    )


def test_stretched_free_span_spans_the_path() -> None:
    """(ℓ_free − w)(1 + T/EA) + s = ℓ_free: the unwound cable, stretched, reaches the end disk."""
    q = np.array([[0.3, 0.9], [1.0, 0.5], [-1.0, 0.6]])
    T = np.array([[3.0, 20.0, 7.0], [1.0, 2.0, 30.0], [5.0, 5.0, 5.0]])
    s = cable_pulls(ROBOT3, q)
    w = motor_angles(ROBOT3, q, T) * ROBOT3.actuation.pull_per_rad
    EA = ROBOT3.cables.axial_stiffness
    free = cable_free_lengths(ROBOT3)[:, None]
    np.testing.assert_allclose((free - w) * (1.0 + T / EA) + s, free * np.ones((1, 3)), rtol=EXACT)


def test_common_mode_is_not_bending() -> None:
    q = np.array([[0.3, 0.4], [1.0, 0.2], [-1.0, 0.6]])
    s = cable_pulls(ROBOT3, q) + 1e-4  # every cable of every unit stretched alike
    np.testing.assert_allclose(common_mode(s), 3e-4, rtol=EXACT)
    np.testing.assert_allclose(
        uv_from_q(joints_from_pulls(ROBOT3, s)), uv_from_q(q), rtol=0, atol=EXACT
    )


def test_batched_driving_map() -> None:
    rng = np.random.default_rng(4)
    q = np.stack([rng.uniform(-3, 3, (5, 2, 3)), rng.uniform(0, 1.5, (5, 2, 3))], axis=-1)
    s = cable_pulls(ROBOT3, q)
    assert s.shape == (5, 2, 3, 3)
    for idx in np.ndindex(5, 2):
        np.testing.assert_allclose(s[idx], cable_pulls(ROBOT3, q[idx]), rtol=0, atol=1e-18)
    assert joints_from_pulls(ROBOT3, s).shape == (5, 2, 3, 2)


def test_wrong_pull_shape_is_rejected() -> None:
    with pytest.raises(ValueError, match="cable pulls"):
        uv_from_pulls(ROBOT3, np.zeros((2, 3)))
