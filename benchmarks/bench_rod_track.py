"""The rod-model estimator tracked at the loop rate (issue 15): time and tracking accuracy.

A press and release on unit 3 of the article's three-unit robot, sampled at 1 kHz: the
load rises smoothly from zero to its peak over 300 ms, holds 100 ms and falls back over
300 ms, while the robot bends unit 3 by 5° more as it presses. Two contacts: a pure
moment at the end disk, out of the bending plane (moment-like, 40 N·mm), and a force
normal to the backbone at σ = 0.6 (point-like, 1.5 N). The samples' tensions come from
the Cosserat reference simulator with the cable lengths held (``solve_cables_held``) at
9 load levels, interpolated in between; the baseline is the reference's free moments
(a perfect calibration).

Reported, in one run:
- ``ContactEstimator.update`` per tick, tracked rod model (the default) and the linear
  path (``model="linear"``), median and p99 of the wall time and of this thread's CPU
  time (``time.thread_time_ns``), in contact and without: targets ≤ 150 µs / ≤ 600 µs in
  contact, ≤ 25 µs without; the load average at the start and the end; also "rod
  deferred", the real-time loop's setting (``defer_background``: a Jacobian build's slice
  runs in ``background()`` after the tick's outputs, not in ``update``), with its
  ``background()`` time;
- offline: samples/s of ``estimate_batch`` with full convergence (``converge=True``):
  target ≥ 2000 per core;
- tracking accuracy: every tick's live estimate (the article's torque, and for the
  point-like contact the torque about o_2) against a fully converged rod solve of the
  same sample, from 20 ms after the contact is first reported: within 1 % of |τ| or
  0.3 N·mm, whichever is larger. The converged solve against the applied load is shown
  beside it (the model's own error against the reference).

Run: ``PYTHONPATH=src python benchmarks/bench_rod_track.py [--sleep | --spin]`` (≈2–3
min). The ticks are paced as the real-time loop paces them (``runtime.timing.wait_until``
with ``LoopConfig.spin_s``: sleep, then yield the last 150 µs before each slot, in
``realtime_thread``). ``--sleep`` sleeps to each slot instead (the pacing of this
benchmark before: a thread that wakes at the slot comes back to cold caches on this
machine, ~30 µs on every tick), ``--spin`` busy-waits the whole period, as the loop does
with ``LoopConfig.spin_s`` set to the period on a dedicated core.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from cathsense.estimation import ContactEstimate, ContactEstimator, EstimatorConfig, estimate_batch
from cathsense.kinematics import arc_points, forward
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import Robot, load_robot
from cathsense.runtime.config import LoopConfig
from cathsense.runtime.timing import realtime_thread, wait_until
from cathsense.sim import PointLoad, SimOptions, Simulator
from cathsense.statics import driving_moments

FloatArray = NDArray[np.float64]
NMM = 1e-3
Q0 = np.radians([[0.0, 30.0], [90.0, 30.0], [0.0, 30.0]])
DBETA = math.radians(5.0)  # unit 3 bends this much more at the peak of the press
LEVELS = np.linspace(0.0, 1.0, 9)  # load fractions solved on the reference
FREE_MS, RISE_MS, HOLD_MS = 50, 300, 100


def _q(f: float) -> FloatArray:
    q = Q0.copy()
    q[2, 1] += f * DBETA
    return q


def _profile() -> FloatArray:
    """Load fraction per 1 ms tick: free, a smooth rise, hold, a smooth fall, free."""
    rise = 0.5 - 0.5 * np.cos(np.linspace(0.0, math.pi, RISE_MS))
    return np.concatenate(
        [np.zeros(FREE_MS), rise, np.ones(HOLD_MS), rise[::-1], np.zeros(FREE_MS)]
    )


def _load(robot: Robot, kind: str, f: float) -> PointLoad:
    q = _q(f)
    if kind == "moment":
        R = forward(robot, q)[2, :3, :3]
        d = R @ np.array([math.cos(0.7), math.sin(0.7), 0.0])  # ⊥ z_2, out of the bending plane
        return PointLoad(2, 1.0, moment=f * 40.0 * NMM * d)
    E = arc_points(robot, q, 2, [0.6])[0, :3, :2]
    d = E @ np.array([math.cos(1.0), math.sin(1.0)])
    return PointLoad(2, 0.6, force=f * 1.5 * d)


def _sequence(robot: Robot, kind: str) -> dict[str, Any]:
    """q (T, 3, 2), tensions (T, 3, 3), baseline M(q) and the applied load per tick."""
    sim = Simulator(robot, SimOptions())
    T_lv, M_free, truth = [], [], []
    for f in LEVELS:
        q = _q(float(f))
        free = solve_cables_held(sim, q).tensions_N
        M_free.append(driving_moments(robot, free))
        ld = _load(robot, kind, float(f))
        res = solve_cables_held(sim, q, (ld,))
        T_lv.append(res.tensions_N)
        # the applied moment, or the force's torque about o_2 in the reference's shape
        truth.append(ld.moment if kind == "moment" else res.loads[0].torque_about_unit_base_Nm[2])
    T_lv_a, M_free_a, truth_a = np.array(T_lv), np.array(M_free), np.array(truth)
    prof = _profile()

    def interp(table: FloatArray, f: float) -> FloatArray:
        return np.array(
            [np.interp(f, LEVELS, table[:, i, j]) for i in range(3) for j in range(table.shape[2])]
        ).reshape(table.shape[1:])

    q = np.array([_q(float(f)) for f in prof])
    T = np.array([interp(T_lv_a, float(f)) for f in prof])

    def baseline(qk: FloatArray) -> FloatArray:
        return interp(M_free_a, float((qk[2, 1] - Q0[2, 1]) / DBETA))

    tau = np.array([[np.interp(f, LEVELS, truth_a[:, j]) for j in range(3)] for f in prof])
    return {"q": q, "T": T, "baseline": baseline, "f": prof, "kind": kind, "truth": tau}


def _estimator(
    robot: Robot, seq: dict[str, Any], calibrated: bool = True, **kw: Any
) -> ContactEstimator:
    """The default estimator on the sequence: with its perfect calibration, or (for timing,
    the loop's path) the free-space model baseline."""
    if not calibrated:
        return ContactEstimator(robot, EstimatorConfig(), **kw)
    return ContactEstimator(
        robot, EstimatorConfig(), baseline="calibrated", calibration=seq["baseline"], **kw
    )


def _run_timed(
    est: ContactEstimator, seq: dict[str, Any], bg: FloatArray | None = None
) -> tuple[list[ContactEstimate], FloatArray, FloatArray]:
    """Estimates, and the wall time and this thread's CPU time (s) of every update
    (``time.thread_time_ns``: what the tick computed, without the time the machine gave
    to other jobs). Paced at 1 kHz as the loop runs it. With the estimator's
    ``defer_background`` (the real-time loop's), its ``background()`` runs after each
    update, as the loop's last stage, its wall time into ``bg``."""
    out, ts, cs = [], np.empty(len(seq["f"])), np.empty(len(seq["f"]))
    start = time.monotonic()
    for k in range(ts.size):
        c0 = time.thread_time_ns()
        t0 = time.perf_counter()
        out.append(est.update(seq["q"][k], seq["T"][k], k * 1e-3))
        ts[k] = time.perf_counter() - t0
        cs[k] = (time.thread_time_ns() - c0) * 1e-9
        if bg is not None:
            assert est._rod is not None
            slice_ = any(h.building for h in est._rod._hyps)
            t0 = time.perf_counter()
            est.background()
            # negative: no build was in progress (the call's own cost)
            bg[k] = (time.perf_counter() - t0) * (1.0 if slice_ else -1.0)
        slot = start + (k + 1) * 1e-3
        if PACING == "spin":  # busy-wait the whole period (LoopConfig.spin_s = period)
            while time.monotonic() < slot:
                pass
        elif PACING == "loop":  # as the loop waits: sleep, then yield the last spin_s
            wait_until(slot, LoopConfig().spin_s)
        elif (rest := slot - time.monotonic()) > 0:
            time.sleep(rest)
    return out, ts, cs


# "loop" (default): the ticks paced as the real-time loop paces them (runtime.timing's
# wait_until, LoopConfig.spin_s, in realtime_thread); --sleep: a plain sleep to each slot;
# --spin: busy-waiting the whole period (a dedicated core)
PACING = "loop"


def main() -> None:
    robot = load_robot("article-3unit")
    print("rod-model estimator, tracked (article-3unit, contact on unit 3)")
    print("  load average at the start: {:.1f} {:.1f} {:.1f}".format(*os.getloadavg()))
    t0 = time.perf_counter()
    seqs = [_sequence(robot, kind) for kind in ("moment", "point")]
    print(f"  reference samples: {time.perf_counter() - t0:.0f} s")
    print("  timing: free-space model baseline (the loop's); accuracy: calibrated baseline")
    kinds = ("contact", "free", "contact-cpu", "free-cpu")
    modes = ("rod", "rod deferred", "linear")
    timing: dict[str, dict[str, list[float]]] = {m: {w: [] for w in kinds} for m in modes}
    deferred_bg: list[float] = []  # the deferred mode's background(), ticks in contact
    for seq in seqs:
        # warm up the compiled kernels on this sequence, then three timed passes
        _run_timed(_estimator(robot, seq, calibrated=False), seq)
        for _ in range(3):
            for m in modes:
                est = _estimator(robot, seq, calibrated=False, model=m.split()[0])
                bg = None
                if m == "rod deferred":
                    est.defer_background = True
                    bg = np.zeros(len(seq["f"]))
                ests, ts, cs = _run_timed(est, seq, bg)
                for k, (e, t, c) in enumerate(zip(ests, ts, cs, strict=True)):
                    where = "contact" if e.contact_unit else "free"
                    timing[m][where].append(float(t))
                    timing[m][where + "-cpu"].append(float(c))
                    if bg is not None and e.contact_unit:
                        deferred_bg.append(float(bg[k]))
        # accuracy: the live (tracked) estimate against full convergence, same samples;
        # the Jacobian builds' slices and S's refinement in update, and deferred to
        # background() after it (the real-time loop's setting)
        conv, _, _ = _run_timed(_estimator(robot, seq, converge=True), seq)
        for deferred in (False, True):
            live_est = _estimator(robot, seq)
            live_est.defer_background = deferred
            bg = np.zeros(len(seq["f"])) if deferred else None
            live, _, _ = _run_timed(live_est, seq, bg)
            assert live_est._rod is not None
            rescues = live_est._rod.stats["rescues"]
            refreshes = live_est._rod.stats["refreshes"]
            first = next(k for k, e in enumerate(live) if e.contact_unit == 3)
            worst, worst_k = 0.0, -1
            worst_ref = 0.0
            fallbacks = sum(e.model_status == "rod-fallback-linear" for e in live)
            onsets = sum(e.model_status == "rod-onset-linear" for e in live)
            n_checked = n_point = 0
            for k in range(first + 20, len(live)):
                a, b = live[k], conv[k]
                if a.contact_unit != 3 or b.contact_unit != 3:
                    continue
                pairs = [(a.torque_base, b.torque_base)]
                if seq["kind"] == "point" and a.observable and b.observable:
                    assert a.torque_origin_base is not None and b.torque_origin_base is not None
                    pairs.append((a.torque_origin_base, b.torque_origin_base))
                    n_point += 1
                for x, y in pairs:
                    allowed = max(0.01 * float(np.linalg.norm(y)), 0.3 * NMM)
                    ratio = float(np.linalg.norm(x - y)) / allowed
                    if ratio > worst:
                        worst, worst_k = ratio, k
                n_checked += 1
                # the converged estimate against the applied load (the model vs the
                # reference, on samples interpolated between reference solves)
                if float(seq["f"][k]) > 0.25:
                    got = b.torque_base if seq["kind"] == "moment" else b.torque_origin_base
                    assert got is not None
                    truth = seq["truth"][k]
                    worst_ref = max(
                        worst_ref, 100 * float(np.linalg.norm(got - truth) / np.linalg.norm(truth))
                    )
            last = max(k for k, e in enumerate(live) if e.contact_unit == 3)
            print(
                f"  {seq['kind']}-like{' (deferred)' if deferred else ''}: contact ticks "
                f"{first}–{last} ({n_checked} checked from "
                f"+20 ms; the point observable in both on {n_point}), worst |live − converged| "
                f"/ max(1 % |τ|, 0.3 N·mm) = {worst:.3f} "
                f"at tick {worst_k} (≤ 1 passes); fallbacks {fallbacks}; onset ticks (linear "
                f"values while the first Jacobian is built) {onsets}; Jacobians built "
                f"{refreshes} ({rescues} in a tick besides the onset); converged vs the "
                f"reference (load > 25 %): max {worst_ref:.2f} %"
            )
    for m in ("rod", "rod deferred"):
        for where in kinds:
            rod = np.array(timing[m][where]) * 1e6
            lin = np.array(timing["linear"][where]) * 1e6
            clock = "CPU" if where.endswith("cpu") else "wall"
            print(
                f"  update, {where.split('-')[0]:7s} ({clock:4s}): {m:12s} median "
                f"{np.median(rod):6.1f} µs, p99 {np.percentile(rod, 99):7.1f} µs, max "
                f"{rod.max():8.1f} µs | linear median {np.median(lin):6.1f} µs, p99 "
                f"{np.percentile(lin, 99):6.1f} µs | ratio of medians "
                f"{np.median(rod) / np.median(lin):4.2f}, of p99 "
                f"{np.percentile(rod, 99) / np.percentile(lin, 99):4.2f} ({rod.size} ticks)"
            )
    b = np.array(deferred_bg) * 1e6
    sl, idle = b[b >= 0], -b[b < 0]
    print(
        f"  deferred background() after each update in contact (wall): a build's slice on "
        f"{100 * sl.size / b.size:.0f} % of {b.size} ticks, median {np.median(sl):6.1f} µs, "
        f"p90 {np.percentile(sl, 90):6.1f} µs; without one median "
        f"{np.median(idle) if idle.size else float('nan'):5.1f} µs"
    )
    for seq in seqs:
        est = _estimator(robot, seq, converge=True, calibrated=False)
        n = len(seq["f"])
        t0, c0 = time.perf_counter(), time.process_time()
        res = estimate_batch(est, np.arange(n) * 1e-3, seq["q"], seq["T"])
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        n_c = int((res.contact_unit > 0).sum())
        lin = _estimator(robot, seq, model="linear", calibrated=False)
        warm = _estimator(robot, seq, model="linear", calibrated=False)
        estimate_batch(warm, np.arange(n) * 1e-3, seq["q"], seq["T"])  # compiled once
        c_lin = time.process_time()
        estimate_batch(lin, np.arange(n) * 1e-3, seq["q"], seq["T"])
        dc_lin = time.process_time() - c_lin
        print(
            f"  offline, converged ({seq['kind']}-like, {n} samples, {n_c} in contact): "
            f"{n / dc:6.0f} samples per CPU-second ({n_c / dc:6.0f} in contact; wall "
            f"{n / dt:6.0f}/s); linear {n / dc_lin:6.0f} per CPU-second"
        )
    print("  load average at the end: {:.1f} {:.1f} {:.1f}".format(*os.getloadavg()))


if __name__ == "__main__":
    import sys

    args = sys.argv[1:]
    PACING = "spin" if "--spin" in args else "sleep" if "--sleep" in args else "loop"
    # one core, and the loop thread's timer slack, switch interval and SCHED_FIFO priority
    # (LoopConfig's: by default none)
    with threadpool_limits(limits=1), realtime_thread(False, LoopConfig().rt_priority):
        main()
