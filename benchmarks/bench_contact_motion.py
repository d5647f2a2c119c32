"""Contact in motion (issue 16): identification and torque while pressing and moving.

    .venv/bin/python benchmarks/bench_contact_motion.py [--plants quasistatic,cosserat]
        [--json out.json]

The disengagement scene (unit 3 pressed sideways into a compliant sphere), virtual time,
the loop as the demo runs it (drive model on, the default speed limit):

- **moving**: unit 3 slides along the tissue at the speed limit, β 30° → 12° → 43° → 30°
  (the script steps the target; the loop's rate limit moves at full speed), then backs
  off in α (90° → 225°, where it is free) and presses back in, three times;
- **at rest**: the same contact held still at β = 14°, 18°, …, 42° (1 s each, the
  estimate averaged over its last 0.2 s).

Reported per plant:
- identification: of the ticks where the plant presses unit 3 only with at least
  ``MIN_FORCE_N`` (0.2 N: ≈ 5 N·mm about o_2 at this contact; a lighter touch near
  release is below what the cables can tell), more than 10 ms after it first does, the
  share the estimator reports on unit 3 (target 100 %);
- onset: from the plant's force reaching ``MIN_FORCE_N`` to the estimator's report
  (≤ 10 ms);
- false contact: ticks reported while the plant has had no contact at all for
  ``FREE_S`` (50 ms: the release of a grazing touch, which the plant makes and breaks
  every few ms near α = −150°, takes the onset confirmation and the drive model's lag);
- live vs converged (issue 15): in issue 15's press (from free into the tissue and back,
  the tip at 5 mm/s), in the slide above and at rest, every tick's live estimate against
  a fully converged rod solve of the same sample (same configuration and per-sample std),
  from 20 ms after each report of a contact: the share within 1 % of |τ| or 0.3 N·mm
  (target: all), the torque about o_2 where both say the point is observable, and the
  ticks where it is observable in both and in one only;
- torque while moving vs at rest at the same pose (unit 3's measured α and β within
  0.2° of a hold's, at speed): |τ_moving − τ_rest| / |τ_rest| of the rendered torque
  (τ_rest the hold's mean), per hold the worst tick and the bias of the moving ticks'
  mean, beside the worst of as many ticks at rest (the reading's own noise floor; target
  ≤ 5 %).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.estimation import ContactEstimator
from cathsense.runtime.loop import LoopConfig
from cathsense.runtime.system import build_sim_system

HEADER = "t_s,mode,unit,alpha_deg,beta_deg,clutch,estop"
MARGIN_S = 0.010
MIN_FORCE_N = 0.2
FREE_S = 0.050
PRESS_MM_S = 5.0  # issue 15's press speed at the tip
TIP_MM_PER_RAD = 10.23  # unit 3's tip per rad of α at the scene's start (forward kinematics)
REST_BETAS = [14.0 + 4.0 * k for k in range(8)]


def moving_script() -> tuple[str, float]:
    """Slide along the tissue, then back off in α and press back in three times."""
    rows = [HEADER, "0,joint,3,90,30,1,0"]
    t = 0.3
    for a, b, hold in [(90, 12, 1.0), (90, 43, 1.6), (90, 30, 0.8)]:
        rows.append(f"{t:.3f},joint,3,{a},{b},1,0")
        t += hold
    for _ in range(3):
        for a, hold in [(225, 3.0), (90, 3.0)]:
            rows.append(f"{t:.3f},joint,3,{a},30,1,0")
            t += hold
    return "\n".join(rows) + "\n", t


def press_script() -> tuple[str, float]:
    """Issue 15's press: from free (α = 225°) into the tissue (α = 90°) and back, the tip
    at 5 mm/s (unit 3's tip circles at 10.2 mm per rad of α at β = 30°)."""
    ramp = math.radians(225.0 - 90.0) * TIP_MM_PER_RAD / PRESS_MM_S
    rows = [HEADER, "0,joint,3,90,30,1,0", "0.3,joint,3,90,30,1,0", "0.8,joint,3,225,30,1,0"]
    t = 1.5
    rows.append(f"{t:.3f},joint,3,225,30,1,0")
    for a, dt in [(90, ramp), (90, 0.5), (225, ramp)]:
        t += dt
        rows.append(f"{t:.3f},joint,3,{a},30,1,0")
    return "\n".join(rows) + "\n", t + 0.3


def rest_script() -> tuple[str, float]:
    rows = [HEADER, "0,joint,3,90,30,1,0"]
    t = 0.3
    for b in REST_BETAS:
        rows.append(f"{t:.3f},joint,3,90,{b:g},1,0")
        t += 1.0
    return "\n".join(rows) + "\n", t


def _run(
    plant: str, script: str, duration: float, plant_rate_Hz: float | None = None
) -> dict[str, np.ndarray]:
    rec: dict[str, list[Any]] = {k: [] for k in ("t", "q3", "unit", "tau", "truth")}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.csv"
        path.write_text(script)
        s = build_sim_system(
            scene="disengage", plant=plant, master="script", script=path, realtime=False,
            config=LoopConfig(), plant_rate_Hz=plant_rate_Hz,
        )  # fmt: skip
        rt = s.runtime
        est = rt.estimator
        update = est.update

        def logged(q: Any, T: Any, t_s: float = 0.0, tension_std_N: Any = None) -> Any:
            e = update(q, T, t_s, tension_std_N=tension_std_N)
            sd = None if tension_std_N is None else np.array(tension_std_N, float)
            rec["inputs"].append((np.array(q, float), np.array(T, float), t_s, sd, e))
            return e

        est.update = logged
        rec["inputs"] = []

        def probe() -> bool:
            try:
                sn = rt.snapshot()
            except RuntimeError:
                return False
            view = s.backend.plant.view()
            units = () if view is None else tuple(int(u) for u in view.contact_units)
            force = 0.0 if view is None else float(np.linalg.norm(view.contact_forces_N))
            rec["t"].append(sn.t_s)
            rec["q3"].append(np.degrees(sn.q_measured[2]))
            rec["unit"].append(sn.estimate.contact_unit)
            rec["tau"].append(1e3 * np.asarray(sn.rendered_torque_Nm))
            pressed = units and set(units) == {3} and force >= MIN_FORCE_N
            rec["truth"].append(3 if pressed else (0 if not units else -1))
            return False

        try:
            rt.run_for(duration, until=probe)
        finally:
            s.close()
    inputs = rec.pop("inputs")
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["live_vs_converged"] = _live_vs_converged(s.robot, est.config, inputs)  # type: ignore[assignment]
    return out


def _live_vs_converged(robot: Any, config: Any, inputs: list[Any]) -> dict[str, Any]:
    """Issue 15's tracking target on the live path: every tick's estimate (the article's
    torque, and the torque about o_2 where both say the point is observable) against a
    fully converged rod solve of the same sample (same config, same per-sample std), from
    20 ms after each contact is first reported: within 1 % of |τ| or 0.3 N·mm. Also
    counted: the ticks where the point is observable in both, and in one only."""
    conv = ContactEstimator(robot, config, baseline="model", converge=True)
    ratios: list[float] = []
    onset, last_unit = -np.inf, 0
    ticks = point_both = point_one = 0
    for q, T, t, sd, live in inputs:
        ref = conv.update(q, T, t, tension_std_N=sd)
        if live.contact_unit and live.contact_unit != last_unit:
            onset = t
        last_unit = live.contact_unit
        if not live.contact_unit or ref.contact_unit != live.contact_unit or t < onset + 0.02:
            continue
        ticks += 1
        pairs = [(live.torque_base, ref.torque_base)]
        if live.observable and ref.observable:
            point_both += 1
            pairs.append((live.torque_origin_base, ref.torque_origin_base))
        elif live.observable or ref.observable:
            point_one += 1
        for a, b in pairs:
            bound = max(0.01 * float(np.linalg.norm(b)), 0.3e-3)
            ratios.append(float(np.linalg.norm(np.asarray(a) - np.asarray(b))) / bound)
    r = np.array(ratios)
    return {
        "compared": int(r.size),
        "ticks": ticks,
        "point_observable_both": point_both,
        "point_observable_one": point_one,
        "within_fraction": float(np.mean(r <= 1.0)) if r.size else None,
        "median_ratio": float(np.median(r)) if r.size else None,
        "p99_ratio": float(np.quantile(r, 0.99)) if r.size else None,
        "max_ratio": float(r.max()) if r.size else None,
    }


def _identification(r: dict[str, np.ndarray]) -> dict[str, Any]:
    t, truth, unit = r["t"], r["truth"], r["unit"]
    onsets = [k for k in range(1, len(t)) if truth[k] == 3 and truth[k - 1] != 3]
    if truth[0] == 3:
        onsets = [0, *onsets]
    since_on = np.full(len(t), np.inf)
    since_off = np.full(len(t), np.inf)  # since the plant last had any contact
    last_on = last_off = -np.inf
    for k in range(len(t)):
        if truth[k] == 3 and (k == 0 or truth[k - 1] != 3):
            last_on = t[k]
        if truth[k] == 0 and k > 0 and truth[k - 1] != 0:
            last_off = t[k]
        since_on[k], since_off[k] = t[k] - last_on, t[k] - last_off
    scored = (truth == 3) & (since_on > MARGIN_S)
    free = (truth == 0) & (since_off > FREE_S)
    delays = []
    for k in onsets[1:] if truth[0] == 3 else onsets:
        hit = np.nonzero(unit[k:] == 3)[0]
        delays.append(None if hit.size == 0 else 1e3 * (t[k + hit[0]] - t[k]))
    return {
        "contact_ticks": int(scored.sum()),
        "identified_fraction": float(np.mean(unit[scored] == 3)) if scored.any() else None,
        "free_ticks": int(free.sum()),
        "false_contact_ticks": int(np.sum(unit[free] != 0)),
        "onset_delays_ms": delays,
    }


def _torque_vs_rest(moving: dict[str, np.ndarray], rest: dict[str, np.ndarray]) -> dict[str, Any]:
    t_r = rest["t"]
    errs = []
    q_m = moving["q3"]
    with np.errstate(divide="ignore", invalid="ignore"):  # repeated ticks' times
        speed = np.hypot(*np.gradient(q_m, moving["t"], axis=0).T)  # °/s of unit 3's (α, β)
    for k in range(len(REST_BETAS)):
        t_end = 0.3 + (k + 1) * 1.0
        sel = (t_r > t_end - 0.2) & (t_r <= t_end - 1e-9)
        tau_rest = rest["tau"][sel].mean(axis=0)
        q_rest = rest["q3"][sel].mean(axis=0)
        near = np.all(np.abs(q_m - q_rest) < 0.2, axis=1) & (speed > 5.0)
        near &= moving["unit"] == 3
        if not near.any() or np.linalg.norm(tau_rest) == 0:
            continue
        scale = float(np.linalg.norm(tau_rest))
        d = np.linalg.norm(moving["tau"][near] - tau_rest, axis=1) / scale
        bias = float(np.linalg.norm(moving["tau"][near].mean(axis=0) - tau_rest)) / scale
        # the worst of as many ticks at rest: the reading's own noise floor
        at_rest = np.sort(np.linalg.norm(rest["tau"][sel] - tau_rest, axis=1) / scale)
        floor = float(at_rest[-max(1, at_rest.size // int(near.sum()))])
        errs.append(
            {"beta_deg": float(q_rest[1]), "rest_Nmm": scale, "worst_rel": float(d.max()),
             "ticks": int(near.sum()), "bias_rel": bias, "rest_worst_rel": floor}
        )  # fmt: skip
    worst = [e["worst_rel"] for e in errs]
    return {
        "holds": errs,
        "median_rel": float(np.median(worst)) if worst else None,
        "max_rel": float(np.max(worst)) if worst else None,
        "max_bias_rel": max((e["bias_rel"] for e in errs), default=None),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="quasistatic,cosserat")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--plant-rate", type=float, default=None, help="Hz (default: the demo's)")
    args = ap.parse_args()
    out = []
    for plant in args.plants.split(","):
        moving = _run(plant, *moving_script(), plant_rate_Hz=args.plant_rate)
        rest = _run(plant, *rest_script(), plant_rate_Hz=args.plant_rate)
        press = _run(plant, *press_script(), plant_rate_Hz=args.plant_rate)
        res = {"plant": plant, **_identification(moving), **_torque_vs_rest(moving, rest)}
        res["live_vs_converged"] = {
            "press at 5 mm/s": press["live_vs_converged"],
            "moving": moving["live_vs_converged"],
            "rest": rest["live_vs_converged"],
        }
        out.append(res)
        delays = [d for d in res["onset_delays_ms"] if d is not None]
        print(
            f"{plant:12s} identified {100 * (res['identified_fraction'] or 0):.2f} % of "
            f"{res['contact_ticks']} contact ticks; false {res['false_contact_ticks']} of "
            f"{res['free_ticks']} free ticks; onsets {len(res['onset_delays_ms'])}, delay "
            f"max {max(delays) if delays else float('nan'):.1f} ms; torque moving vs rest "
            f"worst tick median {100 * (res['median_rel'] or float('nan')):.2f} %, "
            f"max {100 * (res['max_rel'] or float('nan')):.2f} %; mean's bias max "
            f"{100 * (res['max_bias_rel'] or float('nan')):.2f} %",
            flush=True,
        )
        for h in res["holds"]:
            print(
                f"    β {h['beta_deg']:5.1f}°  rest {h['rest_Nmm']:6.2f} N·mm  worst tick "
                f"{100 * h['worst_rel']:5.2f} % ({h['ticks']} ticks; at rest "
                f"{100 * h['rest_worst_rel']:5.2f} %)  mean's bias {100 * h['bias_rel']:5.2f} %"
            )
        for name, lv in res["live_vs_converged"].items():
            if lv["compared"]:
                print(
                    f"    live vs converged ({name}): {100 * lv['within_fraction']:.2f} % of "
                    f"{lv['compared']} within the bound (1 % of |τ| or 0.3 N·mm); error/bound "
                    f"median {lv['median_ratio']:.3f}, p99 {lv['p99_ratio']:.3f}, max "
                    f"{lv['max_ratio']:.3f}; of {lv['ticks']} ticks the point observable in "
                    f"both {lv['point_observable_both']}, in one only {lv['point_observable_one']}"
                )
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()
