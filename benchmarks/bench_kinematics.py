"""Kinematics benchmark (issue 2): single FK median, batched FK throughput, IK median.

Targets: single-configuration FK of article-3unit ≤ 20 µs median; batched FK
≥ 1 million configurations per second. Run: ``.venv/bin/python benchmarks/bench_kinematics.py``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from cathsense.kinematics import forward, inverse, jacobian_uv, tip_pose, uv_from_q
from cathsense.robot import load_robot

FK_SINGLE_TARGET_US = 20.0
FK_BATCH_TARGET_PER_S = 1e6


def _per_call_s(fn: Callable[[], object], calls: int, repeats: int) -> list[float]:
    """Mean time per call (s) of each of ``repeats`` rounds of ``calls`` calls."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out.append((time.perf_counter() - t0) / calls)
    return out


def _random_q(rng: np.random.Generator, beta_max: np.ndarray, batch: int) -> np.ndarray:
    n = beta_max.size
    a = rng.uniform(-np.pi, np.pi, (batch, n))
    b = rng.uniform(0.0, 1.0, (batch, n)) * beta_max
    return np.stack([a, b], axis=-1)


def main() -> None:
    robot = load_robot("article-3unit")
    rng = np.random.default_rng(20240601)
    q = _random_q(rng, robot.beta_max, 1)[0]
    forward(robot, q)  # compile / load the numba cache outside the timing
    jacobian_uv(robot, uv_from_q(q))

    single = _per_call_s(lambda: forward(robot, q), calls=2000, repeats=15)
    fk_us = statistics.median(single) * 1e6

    batch = 200_000
    Q = _random_q(rng, robot.beta_max, batch)
    forward(robot, Q)
    rounds = []
    for _ in range(7):
        t0 = time.perf_counter()
        forward(robot, Q)
        rounds.append(time.perf_counter() - t0)
    per_s = batch / statistics.median(rounds)

    jac = _per_call_s(lambda: jacobian_uv(robot, uv_from_q(q)), calls=500, repeats=9)
    jac_us = statistics.median(jac) * 1e6

    targets = tip_pose(robot, _random_q(rng, robot.beta_max, 60))[:, :3, 3]
    ik_times = []
    reached = 0
    for target in targets:
        t0 = time.perf_counter()
        res = inverse(robot, target)
        ik_times.append(time.perf_counter() - t0)
        reached += bool(res.reached)
    ik_ms = statistics.median(ik_times) * 1e3
    t0 = time.perf_counter()
    batched_ik = inverse(robot, targets)
    ik_batch_ms = (time.perf_counter() - t0) * 1e3 / len(targets)

    ok_single = "OK" if fk_us <= FK_SINGLE_TARGET_US else "MISSED"
    ok_batch = "OK" if per_s >= FK_BATCH_TARGET_PER_S else "MISSED"
    print(f"kinematics benchmark, robot {robot.name} ({robot.n_units} units)")
    print(
        f"  FK single configuration: median {fk_us:7.2f} µs   "
        f"(target ≤ {FK_SINGLE_TARGET_US:g} µs: {ok_single})"
    )
    print(
        f"  FK batched ({batch} configs): {per_s / 1e6:7.2f} M configurations/s   "
        f"(target ≥ {FK_BATCH_TARGET_PER_S / 1e6:g} M/s: {ok_batch})"
    )
    print(f"  tip Jacobian (u, v), single: median {jac_us:7.2f} µs")
    print(
        f"  IK single target: median {ik_ms:7.2f} ms, "
        f"reached {reached}/{len(targets)}; batched IK {ik_batch_ms:.2f} ms/target "
        f"(reached {int(np.sum(batched_ik.reached))}/{len(targets)})"
    )


if __name__ == "__main__":
    main()
