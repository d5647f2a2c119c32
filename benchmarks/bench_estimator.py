"""Estimator benchmarks (issue 3): streaming update with and without the point solve, batch.

Targets: streaming ≤ 10 µs median without the force-and-point solve, ≤ 100 µs
with it; batch ≥ 10 million unit-samples per second. Prints medians from one run.
"""

from __future__ import annotations

import time

import numpy as np

from cathsense.estimation import ContactEstimator, EstimatorConfig, estimate_batch
from cathsense.kinematics import forward
from cathsense.robot import load_robot
from cathsense.statics import PointLoad, QuasiStaticModel, tensions_from_moments
from timing import median_s


def _median_us(fn, n: int = 5000) -> float:
    return median_s(fn, n) * 1e6


def main() -> None:
    robot = load_robot("article-3unit")
    model = QuasiStaticModel(robot)
    q = np.array([[0.3, 0.5], [1.0, 0.4], [-2.0, 0.6]])
    frames = forward(robot, q)
    T_free = model.tensions(q)
    T_contact = model.tensions(q, [PointLoad(2, 0.6, force=frames[2, :3, 0] * 0.8)])
    print("estimator (article-3unit)")
    for label, T, point in (
        ("streaming, no contact", T_free, True),
        ("streaming, contact, no point solve", T_contact, False),
        ("streaming, contact, with point solve", T_contact, True),
    ):
        est = ContactEstimator(robot, EstimatorConfig(debounce=1, solve_point=point))
        us = _median_us(lambda e=est, T=T: e.update(q, T))
        print(f"  {label:40s} {us:8.2f} µs median   ({1e6 / us:,.0f} updates/s)")
    rng = np.random.default_rng(0)
    n_t = 100_000
    qb = np.broadcast_to(q, (n_t, 3, 2)).copy()
    qb[:, :, 1] += rng.uniform(-0.05, 0.05, (n_t, 3))
    T_free_b = tensions_from_moments(robot, model.free_moments(qb))
    for label, dT, point in (
        ("batch, no contact", 0.0 * T_free, True),
        ("batch, contact, no point solve", T_contact - T_free, False),
        ("batch, contact, with point solve", T_contact - T_free, True),
    ):
        # the contact's tension change at the nominal q, added along the perturbed path
        Tb = T_free_b + dT + rng.normal(0, 0.01, (n_t, 3, 3))
        cfg = EstimatorConfig(tension_noise_N=0.01, solve_point=point)
        estimate_batch(ContactEstimator(robot, cfg), np.arange(100), qb[:100], Tb[:100])
        t0 = time.perf_counter()
        estimate_batch(ContactEstimator(robot, cfg), np.arange(n_t), qb, Tb)
        dt = time.perf_counter() - t0
        print(f"  {label:40s} {n_t * 3 / dt / 1e6:8.2f} M unit-samples/s")


if __name__ == "__main__":
    main()
