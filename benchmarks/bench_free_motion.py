"""False contacts in free motion (issue 16): every unit swept in the free scene, virtual time.

    .venv/bin/python benchmarks/bench_free_motion.py [--plants quasistatic,cosserat,kinematic]
        [--speeds 1,3] [--drive both|off|on] [--units 1,2,3] [--json out.json]
    .venv/bin/python benchmarks/bench_free_motion.py --onset     # 5 N·mm detection delay

Per unit (1…N, the others straight) the script master steps the target as the live view's
buttons do (a step of the target; the loop's rate limit then moves at full speed at once):
β 0° → 60° in 5° steps at α = 0°, back to 20°, α 0° → −180° → 180° in 45° steps, β back to
0° in 5° steps, each step held until it has arrived plus 0.15 s. Speeds are multiples of the
master's default limit (``SafetyConfig.max_joint_speed_rad_s``). Reported per plant, speed
and drive model: ticks, the fraction of ticks with a contact reported, contact ticks per
unit, the largest torque, and glove-on ticks (``Runtime.summary()``). Targets: false
contact on ≤ 0.1 % of ticks, the glove never on.

``--drive on`` reads the tensions through the drive model
(:class:`cathsense.estimation.drive.DriveObserver`). When the loop has
``LoopConfig(drive_model=...)`` it is switched on there; until then this script emulates
it around the loop's estimator (the observer's tensions, q re-read with them, and ΔM's
noise widened by the observer's uncertainty the way the friction compensation widens it):
a stand-in for the loop integration, labelled ``emulated`` in the output.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.estimation.drive import DriveObserver, ObserverConfig
from cathsense.runtime.loop import LoopConfig, SafetyConfig
from cathsense.runtime.system import build_sim_system

HOLD_S = 0.15


def _legs() -> list[tuple[float, float]]:
    """(α, β) targets in degrees, in order, from (0, 0)."""
    pts = [(0.0, float(b)) for b in range(5, 65, 5)]
    pts += [(0.0, float(b)) for b in range(55, 15, -5)]
    pts += [(float(a), 20.0) for a in range(-45, -225, -45)]
    pts += [(float(a), 20.0) for a in range(-135, 225, 45)]
    pts += [(180.0, float(b)) for b in range(15, -5, -5)]
    return pts


def _uv(a_deg: float, b_deg: float) -> np.ndarray:
    a, b = math.radians(a_deg), math.radians(b_deg)
    return np.array([b * math.cos(a), b * math.sin(a)])


def sweep_script(units: list[int], speed_rad_s: float) -> tuple[str, float]:
    """The script master's CSV for the sweep of ``units`` (1-based), and its duration (s)."""
    rows = ["t_s,mode,unit,alpha_deg,beta_deg,clutch,estop"]
    t = 0.0
    for u in units:
        prev = (0.0, 0.0)
        rows.append(f"{t:.4f},joint,{u},0,0,1,0")
        t += 0.3
        for a, b in _legs():
            rows.append(f"{t:.4f},joint,{u},{prev[0]:g},{prev[1]:g},1,0")
            t += 0.001  # a step, as the view's buttons give
            rows.append(f"{t:.4f},joint,{u},{a:g},{b:g},1,0")
            dist = float(np.linalg.norm(_uv(a, b) - _uv(*prev)))
            t += dist / speed_rad_s + HOLD_S
            prev = (a, b)
    t += 0.3
    rows.append(f"{t:.4f},joint,{units[-1]},{prev[0]:g},{prev[1]:g},1,0")
    return "\n".join(rows) + "\n", t


class EmulatedDriveModel:
    """The loop's estimator with its tensions read through the drive model (see the module
    doc: a stand-in until ``LoopConfig(drive_model=True)`` exists)."""

    def __init__(self, runtime: Any, config: ObserverConfig | None = None) -> None:
        self.rt = runtime
        self.inner = runtime.estimator
        self.observer = DriveObserver(runtime.robot, config=config)
        self._std0 = np.array(self.inner._std, dtype=float)
        self._r2 = runtime.robot.hole_radii**2
        self._t_from_tau = float(runtime.robot.actuation.tension_from_torque(np.array(1.0)))

    def update(self, q: Any, tensions: Any, t_s: float = 0.0) -> Any:
        state = self.rt._state
        r = self.observer.update(state.t_s, state.position_rad, state.torque_Nm)
        if r.valid:
            tau = r.tension_N / self._t_from_tau
            q, tensions = self.rt._measured_q(dataclasses.replace(state, torque_Nm=tau))
            extra = self._r2 * np.sum(r.model_std_N**2, axis=1)
            self.inner._inv_var = 1.0 / (self._std0**2 + extra)
        return self.inner.update(q, tensions, t_s)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def run(plant: str, speed_factor: float, drive: bool, units: list[int]) -> dict[str, Any]:
    base = SafetyConfig()
    speed = base.max_joint_speed_rad_s * speed_factor
    safety = dataclasses.replace(base, max_joint_speed_rad_s=speed)
    cfg = LoopConfig(safety=safety)
    native = "drive_model" in {f.name for f in dataclasses.fields(LoopConfig)}
    if native:
        cfg = dataclasses.replace(cfg, drive_model=drive)
    text, duration = sweep_script(units, speed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sweep.csv"
        path.write_text(text)
        s = build_sim_system(
            scene="free", plant=plant, master="script", script=path, realtime=False, config=cfg
        )
        try:
            if drive and not native:
                s.runtime.estimator = EmulatedDriveModel(s.runtime)
            t0 = time.perf_counter()
            s.runtime.run_for(duration)
            wall = time.perf_counter() - t0
            summary = s.runtime.summary()
            pl = getattr(s.backend, "plant", None)
            failures = int(getattr(pl, "failures", 0))
        finally:
            s.close()
    ticks = int(summary["loop"]["ticks"])
    contact = sum(summary["contact_ticks_per_unit"].values())
    return {
        "plant": plant,
        "speed_rad_s": speed,
        "speed_factor": speed_factor,
        "drive_model": ("on" if native else "emulated") if drive else "off",
        "ticks": ticks,
        "false_contact_fraction": contact / max(ticks, 1),
        "contact_ticks_per_unit": summary["contact_ticks_per_unit"],
        "max_torque_Nmm_per_unit": summary["max_torque_Nmm_per_unit"],
        "glove_on_ticks": sum(summary["glove_on_ticks"].values()),
        "trips": summary["trips"],
        "plant_failures": failures,  # solves that kept a stale answer (must be 0)
        "wall_s": wall,
    }


def onset_delay(drive: bool, torque_Nmm: float = 5.0, unit: int = 3) -> dict[str, Any]:
    """Detection delay of a contact-like ΔM step of ``torque_Nmm`` on ``unit`` at rest.

    The kinematic plant's ΔM injection on the straight robot (where that plant agrees with
    the loop's reading), 0.5 s after the start; the delay is to the first tick that reports
    the unit (after the estimator's debounce).
    """
    cfg = LoopConfig()
    native = "drive_model" in {f.name for f in dataclasses.fields(LoopConfig)}
    if native:
        cfg = dataclasses.replace(cfg, drive_model=drive)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hold.csv"
        path.write_text("t_s,mode,unit,alpha_deg,beta_deg,clutch,estop\n0,joint,1,0,0,1,0\n")
        s = build_sim_system(
            scene="free", plant="kinematic", master="script", script=path, realtime=False,
            config=cfg,
        )  # fmt: skip
        try:
            rt = s.runtime
            if drive and not native:
                rt.estimator = EmulatedDriveModel(rt)
            rt.run_for(0.5)
            before = sum(rt.summary()["contact_ticks_per_unit"].values())
            dM = np.zeros((s.robot.n_units, 2))
            dM[unit - 1, 1] = torque_Nmm * 1e-3
            t0 = rt.clock()
            s.backend.plant.set_delta_M(dM)
            seen: list[float] = []

            def probe() -> bool:
                try:
                    snap = rt.snapshot()
                except RuntimeError:
                    return False
                if snap.t_s > t0 and snap.estimate.contact_unit == unit and not seen:
                    seen.append(snap.t_s)
                return False

            rt.run_for(0.1, until=probe)
        finally:
            s.close()
    return {
        "drive_model": ("on" if native else "emulated") if drive else "off",
        "torque_Nmm": torque_Nmm,
        "false_contact_ticks_before": before,
        "delay_ms": None if not seen else 1e3 * (seen[0] - t0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="quasistatic,cosserat,kinematic")
    ap.add_argument("--speeds", default="1,3", help="multiples of the default speed limit")
    ap.add_argument("--drive", choices=["both", "off", "on"], default="both")
    ap.add_argument("--units", default="1,2,3")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--onset", action="store_true", help="only the 5 N·mm onset delay")
    args = ap.parse_args()
    units = [int(u) for u in args.units.split(",")]
    drives = {"both": [False, True], "off": [False], "on": [True]}[args.drive]
    if args.onset:
        for d in drives:
            print(json.dumps(onset_delay(d)), flush=True)
        return
    results = []
    print(
        f"{'plant':12s} {'speed':>6s} {'drive':>9s} {'ticks':>7s} {'false %':>8s} "
        f"{'per unit':>18s} {'max N·mm':>8s} {'glove':>6s} {'wall s':>7s} {'plant fail':>10s}"
    )
    for plant in args.plants.split(","):
        for f in (float(x) for x in args.speeds.split(",")):
            for d in drives:
                r = run(plant, f, d, units)
                results.append(r)
                per = "/".join(str(v) for v in r["contact_ticks_per_unit"].values())
                print(
                    f"{plant:12s} {r['speed_rad_s']:6.2f} {r['drive_model']:>9s} "
                    f"{r['ticks']:7d} {100 * r['false_contact_fraction']:8.3f} {per:>18s} "
                    f"{max(r['max_torque_Nmm_per_unit'].values()):8.2f} "
                    f"{r['glove_on_ticks']:6d} {r['wall_s']:7.1f} {r['plant_failures']:10d}",
                    flush=True,
                )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
