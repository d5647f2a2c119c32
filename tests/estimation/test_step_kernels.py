"""The estimator's loop-rate paths against what they replace, to the bit: the fused
per-sample kernels (cathsense.estimation._step_kernels) against the separate calls, and the
estimates and rod fits filled without their frozen __init__ against the constructor's."""

import dataclasses

import numpy as np
import pytest

from cathsense.estimation import ContactEstimator, EstimatorConfig
from cathsense.estimation import _cc_kernels as ck
from cathsense.estimation import _step_kernels as sk
from cathsense.estimation.dm_noise import STD_FLOOR_N, DMNoise, isotropic_weights
from cathsense.kinematics import forward
from cathsense.robot import load_robot
from cathsense.statics import PointLoad, QuasiStaticModel

from .conftest import random_q

R3 = load_robot("article-3unit")


def _constants():
    r = np.ascontiguousarray(R3.hole_radii)
    phi = np.ascontiguousarray(R3.hole_angles)
    K_over_L = R3.bending_stiffness / R3.lengths
    return r, phi, K_over_L, sk.robot_constants(R3.beta_max, r, K_over_L, phi)


def _python_state_machine(chi2, state, on_lvl, off_lvl, release, streak_n):
    """ContactEstimator.update's loop before it was compiled."""
    on, held, below, streak = (state[i] for i in range(4))
    raw = 0
    for i in range(chi2.size):
        x = chi2[i]
        streak[i] = streak[i] + 1 if x > on_lvl else 0
        if on[i] and held[i]:
            below[i] = below[i] + 1 if x <= off_lvl else 0
            on[i] = below[i] < release
            held[i] = on[i]
        else:
            on[i] = x > on_lvl
            below[i] = 0
            held[i] = on[i] and streak[i] >= streak_n
        if on[i]:
            raw = i + 1
    return raw


@pytest.mark.parametrize("use_model", [True, False])
def test_detect_is_step_and_the_state_machine(use_model):
    rng = np.random.default_rng(5)
    r, phi, K_over_L, consts = _constants()
    info = isotropic_weights((r * 0.05) ** 2 * 1.5).info
    on_lvl, off_lvl, release, streak_n = 30.0, 7.5, 2, 3
    settings = sk.settings(on_lvl, off_lvl, release, streak_n, use_model)
    state, ref = np.zeros((4, 3), np.int64), np.zeros((4, 3), np.int64)
    for _ in range(200):
        q = random_q(rng, R3)
        T = rng.uniform(0.0, 3.0, (3, 3))
        base = rng.normal(0.0, 1e-3, (3, 2))
        code, dM0, chi20, uv0 = ck.step(q, T, R3.beta_max, r, phi, K_over_L, base, use_model, info)
        dM, chi2, uv, sig = np.empty((3, 2)), np.empty(3), np.empty((3, 2)), np.empty(3, bool)
        raw = sk.detect(q, T, consts, settings, base, info, state, uv, dM, chi2, sig)
        assert code == ck.STATUS_OK
        assert raw == _python_state_machine(chi20, ref, on_lvl, off_lvl, release, streak_n)
        assert np.array_equal(dM, dM0) and np.array_equal(chi2, chi20) and np.array_equal(uv, uv0)
        assert np.array_equal(sig, ref[0] != 0) and np.array_equal(state, ref)


def test_detect_leaves_the_state_on_an_invalid_sample():
    consts = _constants()[3]
    info = isotropic_weights(np.ones(3)).info
    state = np.arange(12, dtype=np.int64).reshape(4, 3)
    T = np.ones((3, 3))
    T[1, 2] = -1.0
    out = np.empty((3, 2)), np.empty((3, 2)), np.empty(3), np.empty(3, bool)  # uv, dM, χ², sig
    settings = sk.settings(30.0, 7.5, 1, 1, True)
    raw = sk.detect(np.full((3, 2), 0.1), T, consts, settings, np.zeros((3, 2)), info, state, *out)
    assert raw == -ck.STATUS_NEGATIVE
    assert np.array_equal(state, np.arange(12).reshape(4, 3))


def test_std_weights_are_sample_weights():
    rng = np.random.default_rng(2)
    r, phi, _, _ = _constants()
    noise = DMNoise(R3)
    base = isotropic_weights((r * 0.05) ** 2 * 1.5)
    for _ in range(50):
        sd = rng.uniform(0.0, 0.5, (3, 3))
        sd[rng.random((3, 3)) < 0.2] = 0.0  # below the floor
        expect = noise.sample_weights(base, sd)
        got = np.empty((3, 2, 2)), np.empty((3, 2, 2)), np.empty(3), np.full((3, 2, 2), 7.0)
        assert sk.std_weights(sd, r, phi, STD_FLOOR_N, got[3], got[0], got[1], got[2]) == -1
        for a, b in zip(got, expect, strict=True):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1e-3])
def test_std_weights_refuse_a_bad_std(bad):
    r, phi, _, _ = _constants()
    sd = np.full((3, 3), 0.05)
    sd[2, 1] = bad
    cov = np.full((3, 2, 2), 7.0)
    code = sk.std_weights(sd, r, phi, STD_FLOOR_N, cov, cov.copy(), cov.copy(), np.empty(3))
    assert code == sk.BAD_STD
    assert np.all(cov == 7.0)


def _same_fields(a, b):
    assert set(vars(a)) == {f.name for f in dataclasses.fields(a)}
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert type(x) is type(y), f.name
        assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y, f.name


def test_estimates_filled_without_init_are_the_constructors():
    """streaming_estimate and the rod fits (fill_frozen) against their constructors, on a
    press of unit 3 that the rod model tracks."""
    model = QuasiStaticModel(R3)
    q = np.radians([[0.0, 30.0], [90.0, 30.0], [0.0, 35.0]])
    frames = forward(R3, q)
    est = ContactEstimator(R3, EstimatorConfig())
    seen = set()
    for k, f in enumerate(np.concatenate([np.zeros(5), np.linspace(0.0, 1.0, 40)])):
        T = model.tensions(q, [PointLoad(2, 0.6, force=frames[2, :3, 0] * 0.8 * f)])
        e = est.update(q, T, k * 1e-3)
        _same_fields(e, dataclasses.replace(e))
        seen.add((e.contact_unit, e.model_status))
        assert est._rod is not None
        for h in est._rod._hyps:
            if h._last_fit is not None:
                _same_fields(h._last_fit, dataclasses.replace(h._last_fit))
    assert (0, "rod") in seen and (3, "rod") in seen
