"""A stuck cable widens ΔM along its own direction only (stick_policy="cable")."""

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from cathsense.estimation import ContactEstimator, EstimatorConfig
from cathsense.estimation.dm_noise import cable_directions
from cathsense.estimation.friction import (
    STICK,
    CapstanFriction,
    FrictionCompensation,
    FrictionState,
    cable_wrap,
)
from cathsense.kinematics import cable_pulls
from cathsense.robot import load_robot
from cathsense.statics import QuasiStaticModel

R3 = load_robot("article-3unit")
MU = 0.1
SIGMA_N = 0.05


def approach():
    """Unit 3 bends from 10° to 40° in a plane at 90° from its cable 0, whose pull therefore
    does not move (it stays stuck); its cables 1 and 2 slide. q (31, 3, 2)."""
    q = np.zeros((31, 3, 2))
    q[:, :, 0] = [0.3, 1.0, R3.hole_angles[2, 0] + np.pi / 2]
    q[:, :2, 1] = np.radians(20.0)
    q[:, 2, 1] = np.radians(np.linspace(10.0, 40.0, 31))
    return q


def motor_tensions(q, T_end, direction):
    """The motor side of end tensions T_end (N, 3) for the sliding direction codes (N, 3)."""
    return T_end * np.exp(MU * cable_wrap(R3, q) * direction)


def run(policy: str, along_stuck: bool, m_scale: float):
    """The estimator over the approach, then a held contact that changes ΔM_3 by m along
    the stuck cable's direction or across it (through the sliding cables only)."""
    comp = FrictionCompensation(CapstanFriction(MU), stick_policy=policy)
    est = ContactEstimator(R3, EstimatorConfig(tension_noise_N=SIGMA_N), model="linear",
                           friction=comp)  # fmt: skip
    qs, model = approach(), QuasiStaticModel(R3, min_tension=5.0)
    d3 = np.sign(np.diff(cable_pulls(R3, qs)[-2:], axis=0))[0]
    for k in range(qs.shape[0]):
        T_end = model.tensions(qs[k])
        d = np.zeros((3, 3))
        if k > 0:
            d[2] = d3[2]  # the stuck cable (code 0) reads its end tension: the interval's centre
        e = est.update(qs[k], motor_tensions(qs[k], T_end, d), 1e-3 * k)
        assert e.contact_unit == 0
    q = qs[-1]
    v = cable_directions(R3)[2]
    target = v[0] if along_stuck else np.array([-v[0, 1], v[0, 0]])
    m = m_scale * target
    # ΔT of cables 1 and 2 of unit 3 with r·(ΔT_1 v_1 + ΔT_2 v_2) = m (the stuck one unchanged)
    dT = np.linalg.solve(np.stack([v[1], v[2]], axis=1), m / R3.hole_radii[2])
    T_end = model.tensions(q)
    T_end[2, 1:] += dT
    for k in range(5):
        e = est.update(
            q, motor_tensions(q, T_end, np.array([[0, 0, 0], [0, 0, 0], d3[2]])), 0.1 + k
        )
    return e, est


def _m_scale() -> float:
    """|ΔM_3| whose noise-only χ² is 4× the entry threshold."""
    std = R3.hole_radii[2] * SIGMA_N * np.sqrt(1.5)
    return float(np.sqrt(4.0 * EstimatorConfig().chi2_on) * std)


def test_the_approach_leaves_one_cable_of_unit_3_stuck():
    state = FrictionState(R3, FrictionCompensation(CapstanFriction(MU), stick_policy="cable"))
    for q in approach():
        c = state.step(q, QuasiStaticModel(R3, min_tension=5.0).tensions(q))
    assert c.direction[2, 0] == STICK and np.all(c.direction[2, 1:] != STICK)
    assert c.fallback is not None and not c.fallback.any()
    # only the stuck cables carry the stick interval; its covariance is rank one on unit 3
    assert np.all(c.extra_std_N[2, 1:] == 0) and c.extra_std_N[2, 0] > 5 * SIGMA_N
    assert np.linalg.matrix_rank(c.extra_cov_Nm2[2], tol=1e-12 * c.extra_cov_Nm2[2].max()) == 1


def test_contact_across_the_stuck_cable_is_identified():
    e, _ = run("cable", along_stuck=False, m_scale=_m_scale())
    assert e.contact_unit == 3
    assert e.friction_uncertain
    # the all-or-nothing policy reads the whole unit with the stick interval: it misses it
    e_unit, _ = run("unit", along_stuck=False, m_scale=_m_scale())
    assert e_unit.contact_unit == 0


def test_contact_along_the_stuck_cable_meets_its_interval():
    # the same ΔM along the stuck cable's direction lies inside the interval: not significant
    e, _ = run("cable", along_stuck=True, m_scale=_m_scale())
    assert e.contact_unit == 0
    # its χ² is |ΔM|² over the noise plus the interval along that direction, r²·h²
    state = FrictionState(R3, FrictionCompensation(CapstanFriction(MU), stick_policy="cable"))
    qs = approach()
    for q in qs:
        c = state.step(q, QuasiStaticModel(R3, min_tension=5.0).tensions(q))
    r = R3.hole_radii[2]
    var = (r * SIGMA_N) ** 2 * 1.5 + (r * c.extra_std_N[2, 0]) ** 2
    assert e.chi2[2] == pytest.approx(_m_scale() ** 2 / var, rel=1e-6)
    # across it, the noise alone
    e_across, _ = run("cable", along_stuck=False, m_scale=_m_scale())
    assert e_across.chi2[2] == pytest.approx(4.0 * EstimatorConfig().chi2_on, rel=1e-6)


@seed(19)
@settings(max_examples=25, deadline=None)
@given(st.floats(0.5, 30.0), st.floats(0.0, 0.3))
def test_no_cable_stuck_policies_agree(tension_N, mu):
    """Where no cable sticks, the cable policy compensates exactly as the unit policy."""
    q = approach()
    states = [
        FrictionState(R3, FrictionCompensation(CapstanFriction(mu), stick_policy=p))
        for p in ("unit", "cable")
    ]
    T = np.full((3, 3), tension_N)
    for k in range(q.shape[0]):
        q_k = q[k].copy()
        q_k[:, 1] += np.radians(0.5 * k)  # every unit moves: all cables but the 90° ones slide
        out = [s.step(q_k, T) for s in states]
        sliding = ~np.any(out[0].direction == STICK, axis=1)
        np.testing.assert_array_equal(out[0].direction, out[1].direction)
        np.testing.assert_allclose(out[0].tensions_N[sliding], out[1].tensions_N[sliding], rtol=0)
        assert np.all(out[1].extra_cov_Nm2[sliding] == 0.0)
        assert np.all(out[0].extra_cov_Nm2[sliding] == 0.0)


def test_bad_policy_is_refused():
    with pytest.raises(ValueError, match="stick_policy"):
        FrictionCompensation(CapstanFriction(MU), stick_policy="cables")
