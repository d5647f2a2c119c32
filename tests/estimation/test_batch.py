"""The compiled batch path equals the streaming path sample by sample."""

import numpy as np
import pytest

from cathsense.estimation import ContactEstimator, EstimatorConfig, estimate_batch
from cathsense.estimation.estimator import _batch_streaming
from cathsense.kinematics import forward
from cathsense.statics import PointLoad, QuasiStaticModel


@pytest.mark.parametrize("release_debounce", [1, 7])
def test_batch_equals_streaming(robot3, release_debounce):
    rng = np.random.default_rng(11)
    model = QuasiStaticModel(robot3)
    n_t = 120
    q = np.empty((n_t, 3, 2))
    T = np.empty((n_t, 3, 3))
    for k in range(n_t):
        q[k, :, 0] = 0.3 + 0.01 * k
        q[k, :, 1] = [0.4, 0.5 + 0.002 * k, 0.3]
        frames = forward(robot3, q[k])
        loads = []
        if 30 <= k < 70:
            loads = [PointLoad(2, 0.6, force=frames[2, :3, 0] * 0.8)]
        elif 80 <= k < 100:
            loads = [PointLoad(0, 1.0, moment=frames[0, :3, 1] * 0.02)]
        T[k] = model.tensions(q[k], loads) + rng.normal(0, 0.01, (3, 3))
    T[50, 1, 1] = np.nan
    T[90, 0, 0] = -1.0
    cfg = EstimatorConfig(tension_noise_N=0.01, release_debounce=release_debounce)
    t = np.arange(n_t) * 1e-3
    fast = estimate_batch(ContactEstimator(robot3, cfg, model="linear"), t, q, T)
    slow = _batch_streaming(ContactEstimator(robot3, cfg, model="linear"), t, q, T)
    assert set(np.unique(fast.contact_unit)) == {0, 1, 3}
    assert not fast.valid[50] and not fast.valid[90]
    for name in ("valid", "contact_unit", "observable"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    for name in (
        "dM",
        "torque_local",
        "torque_base",
        "force_base",
        "contact_s",
        "torque_origin_base",
    ):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=1e-9, atol=1e-12)


def test_one_dip_below_the_release_level_does_not_release(robot3):
    """A light contact whose χ² dips below the release level once stays reported with
    ``release_debounce``; a run of samples below it releases."""
    model = QuasiStaticModel(robot3)
    q = np.array([[0.3, 0.4], [0.3, 0.5], [0.3, 0.3]])
    frames = forward(robot3, q)
    T_free = model.tensions(q)
    T_on = model.tensions(q, [PointLoad(2, 0.6, force=frames[2, :3, 0] * 0.8)])
    cfg = EstimatorConfig(tension_noise_N=0.01, release_debounce=5)
    est = ContactEstimator(robot3, cfg, model="linear")
    seq = [T_on] * 5 + [T_free] * 4 + [T_on] * 3 + [T_free] * 8
    units = [est.update(q, T, 1e-3 * k).contact_unit for k, T in enumerate(seq)]
    assert units[4] == 3
    assert all(u == 3 for u in units[4:12])  # 4 samples below: kept
    # 5 below release the unit, then `debounce` samples report "no contact"
    assert units[-1] == 0 and units.index(0, 12) == 12 + (5 - 1) + (cfg.debounce - 1)
