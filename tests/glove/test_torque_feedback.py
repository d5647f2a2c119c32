"""Torque feedback for the comparison condition: −k·N on the master."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cathsense.render import torque_feedback
from tests.tolerances import EXACT


def test_minus_k_times_torque() -> None:
    n = np.array([0.01, -0.02, 0.005])
    w = torque_feedback(n, gain=3.0, max_torque_Nm=1.0)
    np.testing.assert_allclose(w.torque_Nm, -3.0 * n, rtol=EXACT, atol=0)
    np.testing.assert_array_equal(w.force_N, np.zeros(3))


def test_rotated_into_master_frame_and_clipped_keeping_direction() -> None:
    c, s = math.cos(0.3), math.sin(0.3)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    n = np.array([0.2, 0.1, 0.0])
    w = torque_feedback(n, gain=10.0, max_torque_Nm=0.5, R_m_0=R)
    assert np.linalg.norm(w.torque_Nm) == pytest.approx(0.5, rel=EXACT)
    d = -(R @ n) / np.linalg.norm(n)
    np.testing.assert_allclose(w.torque_Nm / 0.5, d, atol=EXACT)


def test_non_finite_torque_gives_zero_wrench() -> None:
    w = torque_feedback([math.nan, 0, 0], gain=1.0, max_torque_Nm=1.0)
    assert not w.torque_Nm.any() and not w.force_N.any()


def test_bad_inputs_name_the_field() -> None:
    with pytest.raises(ValueError, match="gain"):
        torque_feedback([0, 0, 0], gain=-1.0, max_torque_Nm=1.0)
    with pytest.raises(ValueError, match="max_torque_Nm"):
        torque_feedback([0, 0, 0], gain=1.0, max_torque_Nm=0.0)
    with pytest.raises(ValueError, match="R_m_0"):
        torque_feedback([0, 0, 0], 1.0, 1.0, R_m_0=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="torque_base_Nm"):
        torque_feedback([0, 0], 1.0, 1.0)
