"""ΔM's 2 × 2 noise covariance, information and whitening (cathsense.estimation.dm_noise)."""

import math

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from cathsense.estimation import dM_noise_std
from cathsense.estimation.dm_noise import (
    cable_directions,
    dM_cov,
    isotropic_weights,
    sample_weights,
    weights,
    whiten_residual,
)
from cathsense.robot import load_robot

R3 = load_robot("article-3unit")
stds = st.lists(st.floats(1e-3, 2.0), min_size=9, max_size=9)  # a noise: at least 1 mN
extras = st.lists(st.floats(0.0, 2.0), min_size=9, max_size=9)


def test_equal_std_is_the_isotropic_noise():
    cov = dM_cov(R3, np.full((3, 3), 0.05))
    expect = dM_noise_std(R3, 0.05) ** 2
    for k in range(3):
        np.testing.assert_allclose(cov[k], expect[k] * np.eye(2), rtol=1e-12, atol=1e-20)


def test_one_cable_widens_only_its_own_direction():
    sd = np.full((3, 3), 0.05)
    sd[2, 0] = 1.0
    extra = dM_cov(R3, sd) - dM_cov(R3, np.full((3, 3), 0.05))
    v = cable_directions(R3)[2, 0]
    across = np.array([-v[1], v[0]])
    r2 = R3.hole_radii[2] ** 2
    assert v @ extra[2] @ v == pytest.approx(r2 * (1.0 - 0.05**2), rel=1e-12)
    assert abs(across @ extra[2] @ across) < 1e-12 * r2
    assert np.all(extra[:2] == 0.0)


@seed(17)
@settings(max_examples=60, deadline=None)
@given(stds, extras)
def test_covariance_psd_and_weights_consistent(base, extra):
    sd = np.array(base).reshape(3, 3)
    cov = dM_cov(R3, sd) + dM_cov(R3, np.array(extra).reshape(3, 3), floor_N=0.0)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-18)
    w = weights(cov)
    for k in range(3):
        np.testing.assert_allclose(w.info[k] @ cov[k], np.eye(2), atol=1e-8)
        big = float(np.abs(w.info[k]).max())
        np.testing.assert_allclose(
            w.whiten[k] @ w.whiten[k], w.info[k], rtol=1e-8, atol=1e-10 * big
        )
        # the isotropic weight is conservative: never more than the information in any direction
        lam_min = np.linalg.eigvalsh(w.info[k])[0]
        assert w.iso[k] ** 2 == pytest.approx(lam_min, rel=1e-8)
    d = np.random.default_rng(0).normal(size=(3, 2)) * 1e-3
    chi2 = np.einsum("ka,kab,kb->k", d, w.info, d)
    wr = whiten_residual(d, w.whiten).reshape(3, 2)
    np.testing.assert_allclose(np.sum(wr**2, axis=1), chi2, rtol=1e-8)


@seed(18)
@settings(max_examples=40, deadline=None)
@given(st.floats(1e-3, 1.0))
def test_no_stuck_cable_reduces_to_the_isotropic_weights(sigma):
    base = isotropic_weights(dM_noise_std(R3, sigma) ** 2)
    assert sample_weights(R3, base) is base
    same = sample_weights(R3, base, np.full((3, 3), sigma), np.zeros((3, 2, 2)))
    for a, b in ((same.info, base.info), (same.whiten, base.whiten)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * float(np.abs(b).max()))
    np.testing.assert_allclose(same.iso, base.iso, rtol=1e-10)


def test_bad_covariance_names_the_unit():
    cov = np.repeat(np.eye(2)[None], 3, axis=0)
    cov[1] = 0.0
    with pytest.raises(ValueError, match="unit 2"):
        weights(cov)
    with pytest.raises(ValueError, match=r"tension_std_N: expected shape \(3, 3\)"):
        dM_cov(R3, np.zeros((3, 2)))
    assert math.isfinite(float(weights(cov + np.eye(2)).iso[1]))


@seed(23)
@settings(max_examples=15, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(0.3, 0.95), st.integers(0, 2))
def test_compiled_and_python_point_solves_agree_with_a_2x2_whitening(h, sigma, stuck):
    """The estimator's compiled point-force solve and the public one whiten alike (the
    same solve with the isotropic weight instead misses σ by ~1e-3 here)."""
    from cathsense.estimation import ConstantCurvatureObservation, bind_observation
    from cathsense.estimation import _cc_kernels as ck
    from cathsense.estimation.solve import solve_point_force
    from cathsense.kinematics import arc_points
    from cathsense.statics.quasistatic import GL_NODES, GL_WEIGHTS, form_code

    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    obs = ConstantCurvatureObservation(R3)
    frames, uv, sens = bind_observation(R3, obs, q)
    c = 2
    E = arc_points(R3, q, c, np.array([sigma]))[0, :3, :2]
    dM = sens(c, sigma).dM_dF @ (E @ np.array([0.8, -0.5]))
    dM += np.random.default_rng(3).normal(0, 2e-5, dM.shape)  # a misfit, so weights matter
    sd = np.full((3, 3), 0.05)
    sd[c, stuck] = np.hypot(0.05, h)
    w = weights(dM_cov(R3, sd))
    py = solve_point_force(sens, frames, uv, R3.lengths, dM, c, 1.0 / w.iso, whiten=w.whiten)
    f, sig, _, tq, _, _ = ck.point_solve(
        frames, uv, R3.lengths, c, dM, w.whiten, form_code(obs.form), GL_NODES, GL_WEIGHTS, 10, 30
    )
    assert sig == pytest.approx(py.sigma, abs=1e-6)
    np.testing.assert_allclose(f, py.force_base, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(tq, py.torque_origin_base, rtol=1e-5, atol=1e-12)
