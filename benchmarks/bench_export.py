"""`cathsense log export` throughput, in MB of MCAP per second (wall and per CPU-second).

    .venv/bin/python benchmarks/bench_export.py [--duration 120] [--demo | --log FILE]

Writes a recording of ``--duration`` s at 1 kHz with the project's recorder, as the
runtime records (``RUNTIME_RATES_Hz``: the raw 1 kHz blocks, estimates at ≤ 100 Hz,
glove commands on change, the Foxglove channels at 20 Hz): by default through the
``Recorder`` API with a scripted run (seconds), with ``--demo`` by ``cathsense demo
--headless --virtual-time --plant kinematic`` (minutes), or times ``--log FILE``. Then
times each export mode in-process, ``main(["log", "export", ...])`` after the imports,
best of 3. Target (issue 18): ≥ 50 MB/s of MCAP, with every channel. The machine's load
(printed) shows directly in the wall figures; CPU-seconds include every thread. ``run
s/s``: seconds of the recorded run exported per wall second (the estimate and glove blocks
made the files ~2.5× smaller than JSON ones, so MB/s undercounts against older files).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from cathsense.cli.main import main
from cathsense.devices.master import MasterInput
from cathsense.devices.robot import MotorState
from cathsense.io.recording import LogReader, Recorder, RUNTIME_RATES_Hz
from cathsense.robot import load_robot

MODES = (
    ("--parquet", "--no-channels"),
    ("--csv", "--no-channels"),
    ("--parquet",),
    ("--csv",),
)
TARGET_MB_S = 50.0


def record(path: Path, duration_s: float) -> None:
    """A scripted run of ``duration_s`` at 1 kHz: joint motion, a contact from 30 % to
    70 % of the run, estimates and glove commands as the runtime sends them."""
    robot = load_robot("article-3unit")
    rng = np.random.default_rng(0)
    n = round(duration_s * 1000)
    with Recorder(
        path,
        robot=robot,
        scene={"name": "disengage"},
        settings={"rate_Hz": 1000.0},
        threaded=False,
        rates_Hz=RUNTIME_RATES_Hz,
    ) as rec:
        rec.master_input(
            MasterInput(0.0, "joint", 2, (math.pi / 2, math.pi / 6), None, True, False)
        )
        rec.setpoint(0.0, np.full((3, 3), 0.2), np.full((3, 2), 0.3))
        base = np.array([[0.22, -0.04, -0.04], [0.41, -0.27, 0.34], [0.59, -0.31, 0.16]])
        glove = np.zeros(6)
        for k in range(n):
            t = k * 1e-3
            # as the demo's sim motors read: positions held between moves, torques in
            # 1 mN·m and tensions in 0.2 N steps, a virtual clock's periods
            pos = base * (1.0 + 0.02 * (k // 3000 % 5))
            tau = np.round(0.02 + 0.01 * np.sin(base + k // 500) + rng.normal(0, 2e-4, (3, 3)), 3)
            rec.motor_state(MotorState(t, pos, tau, None, False))
            rec.tensions(t, np.round(5.0 * (3.0 + 3.0 * np.sin(base + k // 700))) / 5.0)
            rec.loop_timing(
                t, tick=k, period_s=1e-3, late=False,
                compute_s=abs(rng.normal(6e-4, 2e-4)), lateness_s=0.0,
            )  # fmt: skip
            contact = 0.3 * n <= k < 0.7 * n
            torque = rng.normal(0, 3e-3, 3) if contact else np.zeros(3)
            rec.estimate(
                t,
                {
                    "contact_unit": 3 if contact else None,
                    "valid": contact,
                    "torque_base_Nm": torque,
                    "torque_local_Nm": torque[:2],
                    "dM_Nm": rng.normal(0, 5e-3, (3, 2)),
                    "observable": True,
                    "force_base_N": rng.normal(0, 0.2, 3) if contact else None,
                    "contact_s": float(rng.uniform(0.5, 1.0)) if contact else None,
                    "torque_origin_base_Nm": torque,
                    "rendered_torque_Nm": torque,
                    "chi2": rng.uniform(0, 9, 3),
                    "significant": [False, False, contact],
                    "model_status": "rod" if contact else "linear",
                },
            )
            if k % 11 == 0:  # the glove's commands change at ~90 Hz in the demo
                glove[3:5] = (1.0, 1.0) if contact else (0.0, 0.0)
                freq = [0.0, 0.0, 0.0, 40.0 + 0.05 * (k % 100), 40.0, 0.0]
                rec.glove_command(t, {"frequency_Hz": freq, "amplitude": glove.tolist()})


def record_demo(path: Path, duration_s: float) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        main(
            [
                "demo", "--headless", "--virtual-time", "--plant", "kinematic",
                "--duration", str(duration_s), "--log", str(path),
            ]
        )  # fmt: skip


def time_export(log: Path, mode: tuple[str, ...], repeats: int = 3) -> tuple[float, float]:
    """Best (wall s, CPU s) of ``repeats`` in-process exports."""
    best = (math.inf, math.inf)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "out"
        for _ in range(repeats):
            shutil.rmtree(out, ignore_errors=True)
            with contextlib.redirect_stdout(io.StringIO()):
                t0, c0 = time.perf_counter(), time.process_time()
                main(["log", "export", str(log), mode[0], str(out), *mode[1:]])
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            best = min(best, (wall, cpu))
    return best


def main_bench() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0, help="recorded run, s")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--demo", action="store_true", help="record with cathsense demo")
    src.add_argument("--log", type=Path, help="time this recording instead")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        log = args.log
        if log is None:
            log = Path(d) / "bench.mcap"
            t0 = time.perf_counter()
            (record_demo if args.demo else record)(log, args.duration)
            how = "cathsense demo" if args.demo else "Recorder API"
            print(
                f"recorded {args.duration:g} s at 1 kHz ({how}) in {time.perf_counter() - t0:.1f} s"
            )
        mb = log.stat().st_size / 1e6
        run_s = LogReader(log).channels["/robot/motor_state"].message_count / 1000.0
        print(
            f"{log.name}: {mb:.2f} MB, {run_s:g} s at 1 kHz; load {os.getloadavg()[0]:.1f} "
            f"on {os.cpu_count()} CPUs"
        )
        print(
            f"{'export':28s} {'wall s':>7s} {'MB/s':>6s} {'CPU s':>6s} {'MB/CPU-s':>9s} "
            f"{'run s/s':>8s}"
        )
        short = []
        for fmt in ("--parquet", "--csv"):  # warm-up: the imports are not timed
            time_export(log, (fmt, "--no-channels"), 1)
        for mode in MODES:
            wall, cpu = time_export(log, mode, args.repeats)
            print(
                f"{' '.join(mode):28s} {wall:7.3f} {mb / wall:6.1f} {cpu:6.3f} {mb / cpu:9.1f} "
                f"{run_s / wall:8.0f}"
            )
            if mode[0] == "--parquet" and len(mode) == 1 and mb / wall < TARGET_MB_S:
                short.append(f"{' '.join(mode)} {mb / wall:.1f} MB/s")
        print(f"load {os.getloadavg()[0]:.1f} at the end")
        if short:
            print(f"below the {TARGET_MB_S:g} MB/s target (wall): {', '.join(short)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_bench())
