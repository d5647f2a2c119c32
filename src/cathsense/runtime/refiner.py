"""The rod-model refinement beside the 1 kHz loop (opt-in: ``LoopConfig(refine="rod")``).

The loop's linear estimator runs every tick; it misses the backbone's torsion, which
changes the estimated torque by 10–80 % for loads with a component along the backbone
(docs/estimation.md). Re-solving the estimate on the rod model takes 10–80 ms, so it runs
in a worker process (its own interpreter: no GIL contention with the loop), on the
newest in-contact sample whenever it is idle.

Between refinements the loop corrects its live linear torque with the last refinement's
rotation and scale (the similarity taking that sample's linear torque to its refined
one): the glove keeps the linear path's sub-millisecond response and gets the rod
model's direction and magnitude. A correction is used only for the same contacted unit
and while younger than ``max_age_s``; otherwise the linear torque is rendered.

Use it with a plant that twists (the Cosserat plant, or a real robot): the quasi-static
plant has no torsion, and there the correction would add an error, not remove one.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cathsense.render.policy import render_torque as _policy_torque

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Refinement:
    """One refined sample: t_s its loop time, unit (1-based), the linear and refined
    render torques (3,) in frame {0} (the torque about o_(c−1) where observable, else
    the article's torque), and compute_s the worker's time for it."""

    t_s: float
    unit: int
    linear_Nm: FloatArray
    refined_Nm: FloatArray
    compute_s: float


def similarity(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, float]:
    """Rotation (3, 3) and scale s with s·R·src = dst (the shortest rotation)."""
    a, b = float(np.linalg.norm(src)), float(np.linalg.norm(dst))
    if a < 1e-15 or b < 1e-15:
        return np.eye(3), 1.0
    u, v = src / a, dst / b
    axis = np.cross(u, v)
    s, c = float(np.linalg.norm(axis)), float(u @ v)
    if s < 1e-12:
        if c > 0:
            return np.eye(3), b / a
        # opposite: half a turn about any axis ⟂ u
        p = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2.0 * np.outer(p, p) - np.eye(3), b / a
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return R, b / a


def render_torque(est: Any) -> FloatArray:
    """The torque the glove renders (:func:`cathsense.render.policy.render_torque`)."""
    return _policy_torque(est).torque_base_Nm


def _worker(conn: Any, robot_source: str, tension_noise_N: float, elements: int) -> None:
    """Worker process: refine every request (newest first) until told to stop."""
    import time

    from threadpoolctl import threadpool_limits

    from cathsense.estimation import ContactEstimate, dM_noise_std
    from cathsense.estimation.rod_model import RodModel
    from cathsense.estimation.rod_solve import refine_estimate
    from cathsense.robot import load_robot

    with contextlib.suppress(OSError, AttributeError):
        os.nice(19)  # the loop and the plant come first on a shared machine
    threadpool_limits(limits=1)  # small matrices: a BLAS pool would only contend
    robot = load_robot(robot_source)
    model = RodModel(robot, elements)
    std = dM_noise_std(robot, tension_noise_N)
    conn.send(("ready",))
    while True:
        msg = conn.recv()
        while conn.poll():  # only the newest request matters
            msg = conn.recv()
        if msg[0] == "stop":
            return
        _, t, q, T, fields = msg
        t0 = time.perf_counter()
        est = ContactEstimate(**fields)
        lin = render_torque(est)
        try:
            out = refine_estimate(model, est, q, T, std)
            refined = render_torque(out)
        except Exception:  # a refinement that fails leaves the linear torque in place
            refined = lin
        conn.send(("done", t, est.contact_unit, lin, refined, time.perf_counter() - t0))


class Refiner:
    """Owns the worker process; :meth:`submit` and :meth:`correct` are for the loop thread.

    robot_source: a built-in robot name or a robot file (the worker loads it itself);
    rate_Hz: at most this many refinements per second of loop time (the worker runs at
    the lowest priority, and on a two-core machine it shares a core with the plant).
    """

    def __init__(
        self,
        robot_source: str,
        tension_noise_N: float,
        elements_per_unit: int = 8,
        max_age_s: float = 0.25,
        rate_Hz: float = 10.0,
    ) -> None:
        ctx = mp.get_context("spawn")  # the loop process has threads: never fork it
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_worker,
            args=(child, robot_source, tension_noise_N, elements_per_unit),
            daemon=True,
            name="cathsense-refiner",
        )
        self._proc.start()
        child.close()
        self.max_age_s = max_age_s
        self.min_interval_s = 1.0 / rate_Hz
        self._last_submit = -math.inf
        self.ready = False
        self.busy = False
        self.latest: Refinement | None = None
        self.count = 0
        self._R = np.eye(3)
        self._s = 1.0

    def poll(self) -> None:
        try:
            while self._conn.poll():
                msg = self._conn.recv()
                if msg[0] == "ready":
                    self.ready = True
                    continue
                _, t, unit, lin, ref, dt = msg
                self.busy = False
                self.count += 1
                self.latest = Refinement(float(t), int(unit), lin, ref, float(dt))
                self._R, self._s = similarity(lin, ref)
        except (EOFError, OSError):
            self.ready = self.busy = False

    def submit(self, t_s: float, q: FloatArray, tensions: FloatArray, est: Any) -> bool:
        """Hand an in-contact sample to the worker if it is idle; True if it was taken."""
        self.poll()
        if not self.ready or self.busy or not est.contact_unit:
            return False
        if t_s - self._last_submit < self.min_interval_s:
            return False
        fields = {
            "t_s": est.t_s,
            "valid": est.valid,
            "dM": est.dM,
            "chi2": est.chi2,
            "significant": est.significant,
            "contact_unit": est.contact_unit,
            "torque_local": est.torque_local,
            "torque_base": est.torque_base,
            "observable": est.observable,
            "force_base": est.force_base,
            "contact_s": est.contact_s,
            "contact_s_std": est.contact_s_std,
            "torque_origin_base": est.torque_origin_base,
        }
        try:
            self._conn.send(("refine", t_s, np.array(q), np.array(tensions), fields))
        except (BrokenPipeError, OSError):
            self.ready = False
            return False
        self.busy = True
        self._last_submit = t_s
        return True

    def correct(self, t_s: float, unit: int, linear_Nm: FloatArray) -> FloatArray | None:
        """The live linear torque corrected by the last refinement, or None if none applies."""
        ref = self.latest
        if ref is None or ref.unit != unit or not 0.0 <= t_s - ref.t_s <= self.max_age_s:
            return None
        out = self._s * (self._R @ linear_Nm)
        return out if bool(np.all(np.isfinite(out))) and math.isfinite(self._s) else None

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError, OSError):
            self._conn.send(("stop",))
        self._proc.join(timeout=2.0)
        if self._proc.is_alive():
            self._proc.kill()
        self._conn.close()
