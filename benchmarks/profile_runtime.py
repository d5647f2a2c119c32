"""Where a tick's time goes: the runtime benchmark's run with every stage timed.

    .venv/bin/python benchmarks/profile_runtime.py [--duration 20] [--plant cosserat]

The same system as ``bench_runtime.py`` (disengagement scene, scripted master, recording
on, real time). Each stage of ``Runtime.stages`` is wrapped in ``perf_counter_ns`` here,
in the benchmark (the runtime itself carries no per-stage timers), and so are the sim
backend's motor steps, its plant answers, the recorder's writes and the loop's own work
between ticks (the tick's timing record). Prints per part: calls per tick, median, mean
and p99 of the time per tick (µs) and its share of the mean tick. The wrappers add about
0.3 µs a call.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.runtime import stages
from cathsense.runtime.loop import LoopConfig
from cathsense.runtime.system import build_sim_system

_bench = __import__("bench_runtime")


class Timers:
    """Per-tick sums of the time spent in each wrapped part (ns)."""

    def __init__(self, clock: Callable[[], int] = time.perf_counter_ns) -> None:
        self.clock = clock
        self.now: dict[str, int] = defaultdict(int)
        self.calls: dict[str, int] = defaultdict(int)
        self.ticks: dict[str, list[int]] = defaultdict(list)

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        now, calls = self.now, self.calls
        clock = self.clock

        def timed(*args: Any, **kw: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kw)
            finally:
                now[name] += clock() - t0
                calls[name] += 1

        return timed

    def end_tick(self) -> None:
        for name in list(self.now) + [n for n in self.ticks if n not in self.now]:
            self.ticks[name].append(self.now.get(name, 0))
        self.now.clear()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--plant", default="cosserat", choices=["quasistatic", "cosserat"])
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument(
        "--cpu",
        action="store_true",
        help="time the loop thread's CPU time (thread_time_ns: not the time other "
        "processes run on its core) instead of the wall clock",
    )
    args = ap.parse_args()
    tm = Timers(time.thread_time_ns if args.cpu else time.perf_counter_ns)
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "bench.csv"
        script.write_text(_bench._script(args.duration))
        s = build_sim_system(
            scene="disengage",
            plant=args.plant,
            master="script",
            script=script,
            config=LoopConfig(),
            realtime=True,
            record=None if args.no_record else Path(tmp) / "bench.mcap",
        )
        rt, be = s.runtime, s.backend
        rt.stages = [(n, tm.wrap(n, f)) for n, f in rt.stages]
        be._step = tm.wrap("  sim: motor steps", be._step)  # type: ignore[method-assign]

        be._take_answer = tm.wrap("  sim: plant answer", be._take_answer)  # type: ignore[method-assign]
        be.plant.tensions = tm.wrap("  sim: plant.tensions", be.plant.tensions)  # type: ignore[method-assign]
        rt.reader.observe = tm.wrap("  sense: drive observer", rt.reader.observe)  # type: ignore[method-assign]
        for obj, attr in (
            (rt.targets, "update"),
            (rt.targets, "step"),
            (rt.targets, "setpoint"),
            (rt.master, "read"),
            (be, "command"),
            (be, "read"),
            (rt.estimator, "update"),
        ):
            setattr(obj, attr, tm.wrap(f"  {type(obj).__name__}.{attr}", getattr(obj, attr)))
        for attr in ("render_torque", "render_step", "estimate_payload"):
            setattr(stages, attr, tm.wrap(f"  {attr}", getattr(stages, attr)))
        rec = s.recorder
        if rec is not None:
            rec.write = tm.wrap("  recorder.write", rec.write)  # type: ignore[method-assign]
            loop_timing = tm.wrap("between: loop_timing record", rec.loop_timing)

            def timing_and_end(*a: Any, **kw: Any) -> None:
                loop_timing(*a, **kw)
                tm.end_tick()

            rec.loop_timing = timing_and_end  # type: ignore[method-assign]
        else:
            step = rt._step

            def step_and_end(t: float, lateness: float) -> None:
                step(t, lateness)
                tm.end_tick()

            rt._step = step_and_end  # type: ignore[method-assign]
        load0 = os.getloadavg()[0]
        try:
            rt.run_for(args.duration)
        finally:
            summary = rt.summary()
            s.close()
    loop = summary["loop"]
    n = len(next(iter(tm.ticks.values())))
    stage_names = [name for name, _ in rt.stages]
    total = np.zeros(n)
    for name in stage_names:
        total += np.asarray(tm.ticks.get(name, [0] * n)[:n])
    print(
        f"per-stage profile: {args.duration:g} s, plant {args.plant}, recording "
        f"{'off' if args.no_record else 'on'}, {'CPU' if args.cpu else 'wall'} time, "
        f"load {load0:.2f} before, "
        f"{os.getloadavg()[0]:.2f} after, {os.cpu_count()} CPUs; {n} ticks, "
        f"skipped slots {loop['skipped_slots']}, trips {len(summary['trips'])}"
    )
    print(
        f"  compute (loop's own figure) median {loop['compute_ms']['median_ms'] * 1e3:.0f} µs"
        f", period error median {loop['period_error_ms']['median_ms'] * 1e3:.0f} µs, "
        f"within 1 ms {100 * loop['within_1ms_fraction']:.2f} %"
    )
    for trip in summary["trips"]:
        print(f"  trip at {trip['t_s']:.3f} s: {trip['reason']}")
    split = getattr(be, "split_steps", None)
    if split is not None:
        print(f"  sim: motor steps that took the 16 pieces: {split} ({split / n:.3f} a tick)")
    mean_total = float(total[1:].mean())
    print(
        f"  {'part':32s} {'calls/tick':>10s} {'median':>8s} {'mean':>8s} {'p99':>8s} {'share':>6s}"
    )
    order = stage_names + sorted(k for k in tm.ticks if k not in stage_names)
    for name in order:
        x = np.asarray(tm.ticks.get(name, [0] * n)[1:n], dtype=float) / 1e3
        if not len(x):
            continue
        print(
            f"  {name:32s} {tm.calls[name] / n:10.2f} {np.median(x):8.1f} {x.mean():8.1f} "
            f"{np.percentile(x, 99):8.1f} {100 * x.mean() * 1e3 / mean_total:5.1f}%"
        )
    t = total[1:] / 1e3
    print(
        f"  {'sum of stages':32s} {'':10s} {np.median(t):8.1f} {t.mean():8.1f} "
        f"{np.percentile(t, 99):8.1f}"
    )


if __name__ == "__main__":
    main()
