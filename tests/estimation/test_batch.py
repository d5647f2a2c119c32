"""The compiled batch path equals the streaming path sample by sample."""

import numpy as np

from cathsense.estimation import ContactEstimator, EstimatorConfig, estimate_batch
from cathsense.estimation.estimator import _batch_streaming
from cathsense.kinematics import forward
from cathsense.statics import PointLoad, QuasiStaticModel


def test_batch_equals_streaming(robot3):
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
    cfg = EstimatorConfig(tension_noise_N=0.01)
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
