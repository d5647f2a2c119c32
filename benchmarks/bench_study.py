"""Synthetic 24-subject study (both conditions, 1 training + 3 recorded trials each) in the
runtime's quasi-static plant (cathsense.study.plant.RuntimePlant): wall time and the figures
it produces.

    .venv/bin/python benchmarks/bench_study.py [--subjects 24] [--seed 0]

A second run with the same subjects but a rigid hand on the master (hand stiffness × 1000,
so the rendered torque no longer moves the master) shows how much of the torque-vs-
vibrotactile difference comes from that effect. Nothing here is tuned to the article.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from cathsense.cli.main import main as cli_main


def _line(res: dict[str, Any], metric: str) -> str:
    e = res["metrics"][metric]
    t, v, p = e["torque"], e["vibrotactile"], e["paired"]
    lo, hi = p.get("dz_ci", (float("nan"), float("nan")))
    return (
        f"  {metric:22s} torque {t['mean']:7.2f} ± {t['sd']:6.2f}   vibrotactile "
        f"{v['mean']:7.2f} ± {v['sd']:6.2f}   {p['test']}, p = {p.get('p', float('nan')):.3g}, "
        f"d_z = {p.get('dz', float('nan')):.2f} [{lo:.2f}, {hi:.2f}]"
    )


def _print(res: dict[str, Any]) -> None:
    for m in ("completion_time_s", "max_torque_truth_Nmm", "max_torque_est_Nmm"):
        print(_line(res, m))
    fr = res["free_at_end_rate"]
    print(f"  truly free at end: torque {fr['torque']:.0%}, vibrotactile {fr['vibrotactile']:.0%}")


def rigid_hand_run(out: Path, subjects: int, seed: int) -> dict[str, Any]:
    from cathsense.cli import study_cmd
    from cathsense.study.analysis import run_analysis

    original = study_cmd._sim_operator

    def rigid(s: int, sid: str) -> Any:
        op = original(s, sid)
        op.params = dataclasses.replace(
            op.params, hand_stiffness_Nm_per_rad=op.params.hand_stiffness_Nm_per_rad * 1000
        )
        return op

    study_cmd._sim_operator = rigid
    try:
        cli_main(
            [
                "study",
                "simulate",
                "--subjects",
                str(subjects),
                "--seed",
                str(seed),
                "--out",
                str(out),
                "--no-analyze",
            ]
        )
    finally:
        study_cmd._sim_operator = original
    return run_analysis(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--subjects", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim"
        t0 = time.perf_counter()
        try:
            cli_main(
                [
                    "study",
                    "simulate",
                    "--subjects",
                    str(args.subjects),
                    "--seed",
                    str(args.seed),
                    "--out",
                    str(out),
                ]
            )
        except SystemExit as exc:  # pragma: no cover - CLI error path
            raise SystemExit(f"simulate failed: {exc}") from None
        wall = time.perf_counter() - t0
        res = json.loads((out / "analysis.json").read_text())
        n_trials = (out / "records.jsonl").read_text().count('"kind":"trial"')
        print(
            f"synthetic study: {args.subjects} subjects, {n_trials} trials, "
            f"{wall:.1f} s wall ({wall / n_trials * 1e3:.0f} ms/trial; target ≤ 300 s)"
        )
        _print(res)
        print(
            "  article (check F): time 75.58 ± 26.36 vs 41.54 ± 19.57 s; "
            "max torque 112.62 ± 20.42 vs 86.14 ± 5.01 N·mm"
        )
        t1 = time.perf_counter()
        rigid = rigid_hand_run(Path(tmp) / "rigid", args.subjects, args.seed)
        print(
            f"sensitivity, rigid hand (no master displacement), {time.perf_counter() - t1:.1f} s:"
        )
        _print(rigid)


if __name__ == "__main__":
    main()
