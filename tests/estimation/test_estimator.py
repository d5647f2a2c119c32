"""The contact estimator: analytic cases, round trips, noise and bad input (issue 3)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense._kernels.mean import point_pose
from cathsense.estimation import ContactEstimator, EstimatorConfig, check_sample
from cathsense.kinematics import arc_points, forward
from cathsense.statics import PointLoad, QuasiStaticModel, driving_moments
from tests.estimation.conftest import random_q
from tests.tolerances import SOLVER


def _measure(robot, q, loads):
    return QuasiStaticModel(robot).tensions(q, loads)


def _est(robot, **kw):
    """Noise-free round trips: a tiny noise level so every exact change is significant."""
    return ContactEstimator(
        robot, EstimatorConfig(debounce=1, tension_noise_N=1e-9, **kw), model="linear"
    )


def test_planar_moment_about_bending_axis_is_eq19(robot3):
    """Planar robot, moment about the bending axis at unit c's end: only ΔM_c changes, N̂ = −ΔM_c."""
    q = np.array([[0.0, 0.4], [0.0, 0.6], [0.0, 0.3]])
    frames = forward(robot3, q)
    for c in range(3):
        N = 0.03 * frames[c, :3, 1]  # y axis of {c−1} is the bending axis of a planar α = 0 robot
        e = _est(robot3).update(q, _measure(robot3, q, [PointLoad(c, 1.0, moment=N)]))
        assert e.contact_unit == c + 1
        changed = np.linalg.norm(e.dM, axis=1) > 1e-12
        assert list(np.flatnonzero(changed)) == [c]
        np.testing.assert_allclose(e.torque_local, -e.dM[c], rtol=SOLVER, atol=SOLVER * 0.03)
        np.testing.assert_allclose(e.torque_base, N, rtol=SOLVER, atol=SOLVER * 0.03)


@settings(derandomize=True, max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 2), st.floats(0.05, 1.0))
def test_load_on_unit_c_never_changes_distal_units(robot3, seed, c, sigma):
    rng = np.random.default_rng(seed)
    q = random_q(rng, robot3)
    F, N = rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.01
    T0 = _measure(robot3, q, [])
    T1 = _measure(robot3, q, [PointLoad(c, sigma, force=F, moment=N)])
    dM = driving_moments(robot3, T1) - driving_moments(robot3, T0)
    assert np.all(dM[c + 1 :] == 0.0) or np.abs(dM[c + 1 :]).max() < 1e-15


@settings(derandomize=True, max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 2), st.floats(0.0, 2 * math.pi))
def test_pure_moment_round_trip_any_direction(robot3, seed, c, angle):
    rng = np.random.default_rng(seed)
    q = random_q(rng, robot3)
    frames = forward(robot3, q)
    n_local = 0.02 * np.array([math.cos(angle), math.sin(angle)])
    N = frames[c, :3, :2] @ n_local
    e = _est(robot3, solve_point=False).update(
        q, _measure(robot3, q, [PointLoad(c, 1.0, moment=N)])
    )
    assert e.contact_unit == c + 1
    np.testing.assert_allclose(e.torque_local, n_local, rtol=SOLVER, atol=SOLVER * 0.02)
    np.testing.assert_allclose(e.torque_base, N, rtol=SOLVER, atol=SOLVER * 0.02)


@settings(derandomize=True, max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 2), st.floats(0.15, 1.0), st.floats(0.0, 2 * math.pi))
def test_point_force_round_trip(robot3, seed, c, sigma, angle):
    rng = np.random.default_rng(seed)
    q = random_q(rng, robot3, beta_min=0.1)
    frames = forward(robot3, q)
    uv = np.stack([q[:, 1] * np.cos(q[:, 0]), q[:, 1] * np.sin(q[:, 0])], -1)
    pose = np.empty((4, 4))
    point_pose(frames, uv, robot3.lengths, c, sigma, pose)
    F = pose[:3, :2] @ (1.5 * np.array([math.cos(angle), math.sin(angle)]))
    torque = np.cross(pose[:3, 3] - frames[c, :3, 3], F)
    e = _est(robot3).update(q, _measure(robot3, q, [PointLoad(c, sigma, force=F)]))
    assert e.contact_unit == c + 1 and e.observable
    assert e.force_base is not None and e.torque_origin_base is not None
    np.testing.assert_allclose(e.force_base, F, rtol=1e-9, atol=1e-9 * 1.5)
    assert abs(e.contact_s - sigma) < 1e-9
    np.testing.assert_allclose(
        e.torque_origin_base, torque, rtol=1e-9, atol=1e-9 * np.linalg.norm(torque)
    )


def test_unit1_force_not_observable(robot3):
    q = np.array([[0.2, 0.5], [1.0, 0.4], [2.0, 0.3]])
    e = _est(robot3).update(q, _measure(robot3, q, [PointLoad(0, 0.6, force=[0.0, 1.0, 0.0])]))
    assert e.contact_unit == 1
    assert not e.observable and e.force_base is None and e.contact_s is None
    assert np.all(np.isfinite(e.torque_base))


def test_noise_no_false_contact_and_fast_detection(robot3):
    rng = np.random.default_rng(7)
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T0 = _measure(robot3, q, [])
    sigma_T = 0.01 * T0.mean()
    est = ContactEstimator(
        robot3, EstimatorConfig(tension_noise_N=sigma_T, solve_point=False), model="linear"
    )
    false = 0
    for _ in range(10_000):
        false += est.update(q, T0 + rng.normal(0, sigma_T, T0.shape)).contact_unit != 0
    assert false == 0
    frames = forward(robot3, q)
    for c in range(3):
        N = frames[c, :3, :2] @ np.array([0.010, 0.0])  # 10 N·mm
        T1 = _measure(robot3, q, [PointLoad(c, 1.0, moment=N)])
        est.reset()
        hits = [est.update(q, T1 + rng.normal(0, sigma_T, T1.shape)).contact_unit for _ in range(5)]
        assert hits[-1] == c + 1, hits


def test_one_sample_above_entry_over_a_bias_is_no_contact_with_an_onset_streak(robot3):
    """A bias between the release and entry levels (a motor stuck in its Coulomb band)
    with one sample above entry: held as a contact by the hysteresis with onset_streak 1,
    not reported with a streak; a load above entry for the streak is reported then."""
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T0 = _measure(robot3, q, [])
    frames = forward(robot3, q)

    def pressed(m_Nm: float) -> np.ndarray:  # a pure moment on unit 1's end disk
        N = frames[0, :3, :2] @ np.array([m_Nm, 0.0])
        return _measure(robot3, q, [PointLoad(0, 1.0, moment=N)])

    cfg = EstimatorConfig(tension_noise_N=0.05, solve_point=False)
    chi2_1 = ContactEstimator(robot3, cfg, model="linear").update(q, pressed(1e-3)).chi2[0]

    def at(chi2: float) -> np.ndarray:  # χ² is quadratic in the moment
        return pressed(1e-3 * math.sqrt(chi2 / chi2_1))

    on, off = cfg.chi2_on, cfg.chi2_on * cfg.release_ratio
    bias, spike = at(0.5 * (on + off)), at(1.5 * on)
    for streak, reported in ((1, True), (6, False)):
        c = dataclasses.replace(cfg, debounce=streak, onset_streak=streak)
        est = ContactEstimator(robot3, c, model="linear")
        units = [est.update(q, T).contact_unit for T in [T0] * 5 + [spike] + [bias] * 50]
        assert (max(units) > 0) == reported, (streak, units)
    c = dataclasses.replace(cfg, debounce=6, onset_streak=6)
    est = ContactEstimator(robot3, c, model="linear")
    units = [est.update(q, T).contact_unit for T in [T0] * 5 + [spike] * 10]
    assert max(units[:10]) == 0 and units[10] == 1, units
    with pytest.raises(ValueError, match="onset_streak"):
        EstimatorConfig(onset_streak=0)


@pytest.mark.parametrize(
    "bad",
    ["nan_q", "inf_tension", "negative_tension", "beta_beyond_limit"],
)
def test_invalid_sample_is_flagged_and_estimate_held(robot3, bad):
    q = np.array([[0.0, 0.4], [0.0, 0.6], [0.0, 0.3]])
    frames = forward(robot3, q)
    T = _measure(robot3, q, [PointLoad(2, 1.0, moment=0.03 * frames[2, :3, 1])])
    est = _est(robot3)
    good = est.update(q, T)
    qb, Tb = q.copy(), T.copy()
    if bad == "nan_q":
        qb[1, 0] = np.nan
    elif bad == "inf_tension":
        Tb[0, 1] = np.inf
    elif bad == "negative_tension":
        Tb[2, 2] = -1.0
    else:
        qb[0, 1] = robot3.beta_max[0] + 0.1
    assert check_sample(robot3, qb, Tb) is not None
    e = est.update(qb, Tb, t_s=1.0)
    assert not e.valid and e.t_s == 1.0
    assert e.contact_unit == good.contact_unit
    np.testing.assert_array_equal(e.torque_base, good.torque_base)
    assert np.all(np.isfinite(e.dM)) and np.all(np.isfinite(e.torque_base))


def test_first_sample_invalid_returns_zeros(robot3):
    e = _est(robot3).update(np.full((3, 2), np.nan), np.ones((3, 3)))
    assert not e.valid and e.contact_unit == 0 and np.all(e.dM == 0)


def test_tare_baseline(robot3):
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    T0 = _measure(robot3, q, []) + 0.3  # common-mode offset the model does not know
    T0[1, 0] += 0.2  # and a differential bias
    est = ContactEstimator(robot3, EstimatorConfig(debounce=1), baseline="tare", model="linear")
    with pytest.raises(ValueError, match="tare"):
        est.update(q, T0)
    est.tare(np.stack([T0, T0]))
    assert est.update(q, T0).contact_unit == 0


@pytest.mark.parametrize("model", ["linear", "rod"])
def test_point_solve_is_published_and_observable_only_where_determined(robot3, model):
    """The configured noise (0.05 N): a firm point force leaves σ's std far below 10 % of
    σ (observable); a light one (detected, on unit 2) leaves it above (not observable).
    Both publish the point solve's values and std, and observable follows the gate."""
    q = np.array([[0.2, 0.5], [1.0, 0.4], [2.0, 0.3]])
    E = arc_points(robot3, q, 2, [0.6])[0, :3, :2]
    seen = []
    for f in (0.03, 1.5):
        F = E @ (f * np.array([0.6, 0.8]))
        est = ContactEstimator(robot3, EstimatorConfig(debounce=1), model=model, converge=True)
        e = est.update(q, _measure(robot3, q, [PointLoad(2, 0.6, force=F)]))
        assert e.contact_unit >= 2 and e.force_base is not None and e.contact_s is not None
        assert e.contact_s_std is not None and e.torque_origin_base is not None
        assert e.observable == (e.contact_s_std <= 0.1 * e.contact_s)
        seen.append(e.observable)
    assert seen == [False, True]


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="tension_noise_N"):
        EstimatorConfig(tension_noise_N=0.0)
    with pytest.raises(ValueError, match="false_alarm"):
        EstimatorConfig(false_alarm=2.0)
    with pytest.raises(ValueError, match="point_rel_std_max"):
        EstimatorConfig(point_rel_std_max=math.nan)


class _Wrapped:
    """An observation model that is not the CC class, to drive the generic solve path."""

    def __init__(self, robot):
        from cathsense.estimation import ConstantCurvatureObservation

        self._inner = ConstantCurvatureObservation(robot)
        self.name = "wrapped"

    def sensitivity(self, q, unit, sigma):
        return self._inner.sensitivity(q, unit, sigma)


def test_generic_interface_path_matches_compiled_path(robot3):
    q = np.array([[0.3, 0.5], [1.0, 0.7], [-2.0, 0.6]])
    frames = forward(robot3, q)
    uv = np.stack([q[:, 1] * np.cos(q[:, 0]), q[:, 1] * np.sin(q[:, 0])], -1)
    pose = np.empty((4, 4))
    point_pose(frames, uv, robot3.lengths, 2, 0.45, pose)
    F = pose[:3, :2] @ np.array([0.7, -0.4])
    T = _measure(robot3, q, [PointLoad(2, 0.45, force=F)])
    cfg = EstimatorConfig(debounce=1, tension_noise_N=1e-9)
    fast = ContactEstimator(robot3, cfg, model="linear").update(q, T)
    slow = ContactEstimator(robot3, cfg, observation=_Wrapped(robot3)).update(q, T)
    assert fast.contact_unit == slow.contact_unit == 3
    np.testing.assert_allclose(slow.torque_base, fast.torque_base, rtol=1e-9)
    np.testing.assert_allclose(slow.force_base, F, rtol=1e-8)
    np.testing.assert_allclose(fast.force_base, F, rtol=1e-9)
    assert abs(slow.contact_s - 0.45) < 1e-8
