"""The estimator inside the loop: per-update time and the rod tracker's in-tick work.

    .venv/bin/python benchmarks/bench_estimator_loop.py [--plant quasistatic] [--duration 20]

``bench_runtime.py``'s scene and script (the disengagement scene: in contact, back off,
press again), run on a virtual clock with the real-time loop's estimator settings (stale
rod Jacobians built in slices over the ticks). Reported: every ``ContactEstimator.update``
wall time (median, p90, p99, ticks over 1 ms), the tracker's Jacobians installed, and
those built whole in a tick to rescue an undone step (~1 ms each: the real-time loop's
long ticks). Wall times include this machine's load; the event counts do not depend on it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench_runtime import _script
from cathsense.runtime.loop import LoopConfig
from cathsense.runtime.system import build_sim_system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="quasistatic")
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    rows: list[tuple[float, int, int, int]] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "script.csv"
        path.write_text(_script(args.duration))
        s = build_sim_system(
            scene="disengage", plant=args.plant, master="script", script=path,
            realtime=False, config=LoopConfig(),
        )  # fmt: skip
        est = s.runtime.estimator
        tracker = est._rod
        assert tracker is not None
        tracker.background = True  # as in real time
        update = est.update

        def timed(q: Any, T: Any, t_s: float = 0.0, tension_std_N: Any = None) -> Any:
            before = dict(tracker.stats)
            t0 = time.perf_counter_ns()
            e = update(q, T, t_s, tension_std_N=tension_std_N)
            dt = time.perf_counter_ns() - t0
            st = tracker.stats
            rows.append(
                (dt / 1e3, st["refreshes"] - before["refreshes"],
                 st["rescues"] - before["rescues"], e.contact_unit)
            )  # fmt: skip
            return e

        est.update = timed
        try:
            s.runtime.run_for(args.duration)
        finally:
            s.close()
    r = np.array(rows[10:])  # the first ticks compile and warm the kernels
    dt, contact = r[:, 0], r[:, 3] > 0
    q = np.quantile(dt, [0.5, 0.9, 0.99])
    print(
        f"estimator in the loop ({args.plant}, {len(dt)} updates, {int(contact.sum())} in "
        f"contact): median {q[0]:.0f} µs, p90 {q[1]:.0f} µs, p99 {q[2]:.0f} µs, over 1 ms "
        f"{int(np.sum(dt > 1000))}"
    )
    print(
        f"  Jacobians installed on {int(np.sum(r[:, 1] > 0))} ticks "
        f"({100 * np.mean(r[:, 1] > 0):.1f} %; built in slices over earlier ticks), of them "
        f"built whole in the tick, rescuing an undone step: {int(np.sum(r[:, 2] > 0))} "
        f"({100 * np.mean(r[:, 2] > 0):.1f} %)"
    )


if __name__ == "__main__":
    main()
