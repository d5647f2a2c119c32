"""Runtime loop timing: a headless real-time run at 1 kHz with the sim backend.

    .venv/bin/python benchmarks/bench_runtime.py [--duration 60] [--plant quasistatic]

Targets (issue 7): median tick period error ≤ 0.1 ms, ≥ 99 % of ticks within 1 ms of their
schedule, median latency from the torque sample to the glove command ≤ 1 ms. The run is the
disengagement scene with a scripted master (in contact, back off, press again, repeat) and
the recording on, as ``cathsense demo --headless`` runs it. Other load on the machine shows
up directly in these figures: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from cathsense.runtime.system import build_sim_system


def _script(duration_s: float) -> str:
    rows = ["t_s,mode,unit,alpha_deg,beta_deg,clutch,estop"]
    t = 0.0
    while t < duration_s + 10:
        rows += [
            f"{t:.1f},joint,3,90,30,1,0",
            f"{t + 2:.1f},joint,3,90,30,1,0",
            # disengage as the article's task does, then come back nearly straight and press
            # again the way the scene started (re-entering from the far side wedges the unit
            # into the sphere and trips the 60 N tension limit, which latches the safe state)
            f"{t + 5:.1f},joint,3,225,45,1,0",
            f"{t + 6:.1f},joint,3,225,5,1,0",
            f"{t + 7:.1f},joint,3,90,5,1,0",
        ]
        t += 10.0
    return "\n".join(rows) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="run length, s")
    ap.add_argument(
        "--plant", default="quasistatic", choices=["quasistatic", "cosserat", "kinematic"]
    )
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--pin-cpu0", action="store_true", help="pin the loop thread to CPU 0")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "bench.csv"
        script.write_text(_script(args.duration))
        from cathsense.runtime.loop import LoopConfig

        s = build_sim_system(
            scene="disengage",
            plant=args.plant,
            master="script",
            script=script,
            config=LoopConfig(rate_Hz=args.rate, pin_cpu0=args.pin_cpu0),
            realtime=True,
            record=None if args.no_record else Path(tmp) / "bench.mcap",
        )
        load0 = os.getloadavg()[0]
        t0 = time.monotonic()
        try:
            s.runtime.run_for(args.duration)
        finally:
            wall = time.monotonic() - t0
            summary = s.runtime.summary()
            s.close()
    loop = summary["loop"]
    per = loop["period_error_ms"]["median_ms"]
    within = loop["within_1ms_fraction"]
    lat = loop["torque_to_glove_latency_ms"]["median_ms"]
    print(
        f"runtime benchmark: {args.duration:g} s at {args.rate:g} Hz, plant {args.plant}, "
        f"recording {'off' if args.no_record else 'on'}, wall {wall:.1f} s, "
        f"load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after, on "
        f"{os.cpu_count()} CPUs"
    )
    print(
        f"  ticks {loop['ticks']}, late {loop['late_ticks']} "
        f"({100 * loop['late_fraction']:.3f} %), skipped slots {loop['skipped_slots']}"
    )
    print(
        f"  median tick period error  {per:.4f} ms   (target <= 0.1)  "
        f"{'ok' if per <= 0.1 else 'MISSED'}"
    )
    print(
        f"  ticks within 1 ms of slot {100 * within:.3f} %  (target >= 99)   "
        f"{'ok' if within >= 0.99 else 'MISSED'}"
    )
    print(
        f"  torque -> glove latency   {lat:.4f} ms median, "
        f"{loop['torque_to_glove_latency_ms']['p99_ms']:.3f} ms p99 (target median <= 1)  "
        f"{'ok' if lat <= 1.0 else 'MISSED'}"
    )
    print(
        f"  compute per tick          {loop['compute_ms']['median_ms']:.3f} ms median, "
        f"{loop['compute_ms']['p99_ms']:.3f} ms p99, {loop['compute_ms']['max_ms']:.2f} ms max"
    )
    print(
        json.dumps(
            {
                "loop": loop,
                "contact_ticks_per_unit": summary["contact_ticks_per_unit"],
                "trips": summary["trips"],
            }
        )
    )


if __name__ == "__main__":
    main()
