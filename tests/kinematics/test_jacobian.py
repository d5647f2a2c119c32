"""Tip Jacobians against central finite differences (seeded property tests)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cathsense.kinematics import forward, forward_uv, jacobian, jacobian_uv
from cathsense.robot import Robot, load_robot
from tests.tolerances import FD_REL

ROBOT3 = load_robot("article-3unit")
ROBOT1 = load_robot("article-1unit")
H = 1e-6  # central-difference step (rad): truncation ~h², rounding ~eps/h, both ≪ 1e-6


def _vee(W: np.ndarray) -> np.ndarray:
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def _central_differences(fk: object, x: np.ndarray) -> np.ndarray:
    """(6, n) columns: tip linear velocity, and ω from Ṙ·Rᵀ, per unit change of x (n,)."""
    assert callable(fk)
    T = fk(x)
    out = np.empty((6, x.size))
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx.flat[k] = H
        Tp, Tm = fk(x + dx), fk(x - dx)
        dT = (Tp - Tm) / (2 * H)
        out[:3, k] = dT[:3, 3]
        out[3:, k] = _vee(dT[:3, :3] @ T[:3, :3].T)
    return out


def _assert_columns_match(J: np.ndarray, J_fd: np.ndarray, scale_lin: float) -> None:
    """Each column's linear and angular parts agree to FD_REL relative to their size."""
    for k in range(J.shape[1]):
        for rows, floor in ((slice(0, 3), scale_lin), (slice(3, 6), 1.0)):
            a, b = J[rows, k], J_fd[rows, k]
            # floor: a column that is zero analytically must be zero to FD_REL of the scale
            ref = max(float(np.linalg.norm(a)), 1e-3 * floor)
            assert np.linalg.norm(a - b) <= FD_REL * ref, (k, a, b)


def _uv_strategy(robot: Robot) -> st.SearchStrategy[np.ndarray]:
    bmax = float(robot.beta_max.min()) / math.sqrt(2.0)
    return arrays(
        np.float64,
        (robot.n_units, 2),
        elements=st.one_of(st.floats(-bmax, bmax), st.just(0.0), st.floats(-1e-4, 1e-4)),
    )


@settings(derandomize=True, max_examples=60, deadline=None)
@given(uv=_uv_strategy(ROBOT3))
def test_jacobian_uv_matches_central_differences(uv: np.ndarray) -> None:
    """Including straight units (u = v = 0), where (α, β) is singular."""

    def fk(x: np.ndarray) -> np.ndarray:
        return forward_uv(ROBOT3, x.reshape(3, 2))[-1]

    J = jacobian_uv(ROBOT3, uv)
    assert J.shape == (6, 6)
    _assert_columns_match(J, _central_differences(fk, uv.ravel()), ROBOT3.total_length)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    alpha=arrays(np.float64, (3,), elements=st.floats(-math.pi, math.pi)),
    beta=arrays(np.float64, (3,), elements=st.floats(0.05, math.pi / 2)),
)
def test_jacobian_alpha_beta_matches_central_differences(
    alpha: np.ndarray, beta: np.ndarray
) -> None:
    """Away from β = 0 (where ∂/∂α vanishes)."""
    q = np.stack([alpha, beta], axis=-1)

    def fk(x: np.ndarray) -> np.ndarray:
        return forward(ROBOT3, x.reshape(3, 2))[-1]

    J = jacobian(ROBOT3, q)
    assert J.shape == (6, 6)
    _assert_columns_match(J, _central_differences(fk, q.ravel()), ROBOT3.total_length)


def test_single_unit_jacobian_at_straight_is_analytic() -> None:
    """At u = v = 0: ∂p/∂u = (L/2, 0, 0), ∂ω/∂u = (0, 1, 0); ∂p/∂v = (0, L/2, 0), ∂ω/∂v = −x."""
    L = ROBOT1.units[0].length
    J = jacobian_uv(ROBOT1, np.zeros((1, 2)))
    expected = np.array(
        [[L / 2, 0.0], [0.0, L / 2], [0.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 0.0]]
    )
    np.testing.assert_allclose(J, expected, atol=1e-15)


def test_jacobian_batched_equals_per_sample() -> None:
    rng = np.random.default_rng(2)
    uv = rng.uniform(-0.8, 0.8, (2, 3, 3, 2))
    J = jacobian_uv(ROBOT3, uv)
    assert J.shape == (2, 3, 6, 6)
    for idx in np.ndindex(2, 3):
        np.testing.assert_allclose(J[idx], jacobian_uv(ROBOT3, uv[idx]), rtol=0, atol=1e-15)
