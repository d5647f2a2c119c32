"""The torsion model (twist_model) against closed forms, and its refinement round trip."""

import numpy as np

from cathsense.estimation import dM_noise_std
from cathsense.estimation.twist_model import Load, solve_twist
from cathsense.estimation.twist_solve import refine_moment
from cathsense.kinematics import forward
from cathsense.statics import QuasiStaticModel
from tests.tolerances import EXACT, SOLVER


def test_no_load_is_the_free_space_model(robot3):
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T = QuasiStaticModel(robot3).tensions(q)
    st = solve_twist(robot3, q, T, [])
    np.testing.assert_allclose(st.moments, QuasiStaticModel(robot3).moments(q), atol=EXACT)
    assert np.all(st.twist_end_rad == 0.0)


def test_straight_unit_pure_torsion_closed_form(robot1):
    q = np.array([[0.0, 0.0]])
    T = np.full((1, 3), 2.0)
    Mt = 0.004
    st = solve_twist(robot1, q, T, [Load(0, 1.0, np.zeros(3), np.array([0.0, 0.0, Mt]))])
    u = robot1.units[0]
    gj_eff = u.torsional_stiffness + T.sum() * u.hole_radius**2
    assert abs(st.twist_end_rad[0] - Mt * u.length / gj_eff) < SOLVER * abs(st.twist_end_rad[0])
    # a pure torque is not a bending load: the cables read nothing
    np.testing.assert_allclose(st.moments, 0.0, atol=1e-15)


def test_refine_moment_round_trip_through_the_model(robot3):
    q = np.radians(np.array([[0.0, 30.0], [0.0, 30.0], [0.0, 20.0]]))
    model = QuasiStaticModel(robot3)
    T = model.tensions(q)
    R = forward(robot3, q)[2, :3, :2]
    n_true = np.array([0.006, 0.008])
    st = solve_twist(robot3, q, T, [Load(2, 1.0, np.zeros(3), R @ n_true)])
    dM = st.moments - solve_twist(robot3, q, T, []).moments
    est = refine_moment(robot3, q, T, dM, 2, n_true * 0.8, dM_noise_std(robot3, 1e-3))
    np.testing.assert_allclose(est.torque_base, R @ n_true, rtol=1e-6, atol=1e-9)
