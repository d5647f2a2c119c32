"""The teleoperation loop: master → robot → estimator → glove, at a fixed rate.

:class:`Runtime` runs one tick as an ordered list of stages (``Runtime.stages``), each a
small function of the tick's :class:`Tick` record; the pieces they call live in their own
modules::

    requests   safety.SafetyMonitor   a pending reset (resume holding where the robot is)
                                      or e-stop
    master     targets.Targets        master.read() → q_target (clutch, IK, limits)
    setpoint   targets.Targets        rate-limited q_cmd → θ = motor_angles(q, T_free(q))
                                      → backend.command(θ)
    sense      sensing.JointReader    backend.read() → tensions T = η·G·τ/ρ and q
    check      safety.SafetyMonitor   robot fault, stalled feedback, tension limit
    estimate   cathsense.estimation   estimator.update(q, T) → contact unit and torque
    render     cathsense.render       the rendered torque → glove command (vibrotactile)
    glove      outputs.Outputs        glove.send (keep-alive; a lost link trips)
    feedback   outputs.Outputs        k·N to the master (torque condition)
    record     cathsense.io           every signal to the recording
    publish    (the runtime)          the view's snapshot and ΔM history
    background cathsense.estimation   estimator.background(): a slice of a rod Jacobian
                                      being built, after the outputs (real time only)

The stage methods and the :class:`Tick` record are in stages.py (:class:`TickStages`,
a mixin of :class:`Runtime`); this module builds the runtime and runs it.

Timing (timing.py): ticks sit on a fixed grid t0 + k·Δt; late ticks are counted, missed
slots skipped. Safety (safety.py): every trip latches until :meth:`Runtime.reset`; the
glove goes all-off, the robot holds, no set-points are sent, the master's feedback is
zeroed. Nothing non-finite reaches a motor or the glove: set-points are checked before
``command`` and GloveCommand refuses NaN.

Life cycle: build, :meth:`Runtime.open` (reads the robot, warms every kernel a tick uses,
enables the robot, sends the first set-point), then :meth:`run_for` (blocking) or
:meth:`start`/:meth:`stop` (a loop thread), and :meth:`close`. Without ``realtime`` the
loop runs on a virtual clock (the sim backend is advanced by Δt per tick, no sleeping).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from cathsense.devices.glove.base import GloveDevice
from cathsense.devices.master.base import MasterDevice, MasterInput
from cathsense.devices.robot.base import MotorState, RobotBackend
from cathsense.estimation import ContactEstimate
from cathsense.render import MOTOR_NAMES, RenderState, UnitTorque
from cathsense.render import step as render_step
from cathsense.render.policy import render_torque
from cathsense.robot import Robot
from cathsense.runtime.config import (
    FEEDBACK_MODES,
    LoopConfig,
    Snapshot,
    make_estimator,
    make_reader,
)
from cathsense.runtime.outputs import Outputs
from cathsense.runtime.safety import SafetyConfig, SafetyMonitor, positive
from cathsense.runtime.stages import Stage, Tick, TickStages
from cathsense.runtime.targets import Targets, setpoint_model
from cathsense.runtime.timing import LoopStats, VirtualClock, realtime_thread, wait_until
from cathsense.util.types import FloatArray

# warm-up ticks in contact: the onset, a Jacobian built in slices, the steps after it
WARM_TICKS = 40


class Runtime(TickStages):
    """The teleoperation loop over a robot backend, a master device and a glove.

    robot: the description the models use; backend: opened RobotBackend (enabled by
    :meth:`open`); master, glove: opened devices (glove may be None); recorder: a
    :class:`cathsense.io.recording.Recorder` or None; start_q: (N, 2) initial target
    (default: what the robot reads at :meth:`open`).

    Building has no side effects on the devices; :meth:`open` reads and enables the
    robot. Then :meth:`run_for` (blocking, in this thread) or :meth:`start` /
    :meth:`stop` (a loop thread); the watchdog thread runs in both cases.
    """

    def __init__(
        self,
        robot: Robot,
        backend: RobotBackend,
        master: MasterDevice,
        glove: GloveDevice | None = None,
        config: LoopConfig | None = None,
        *,
        recorder: Any = None,
        start_q: FloatArray | None = None,
    ) -> None:
        self.robot = robot
        self.backend = backend
        self.master = master
        self.glove = glove
        self.config = cfg = config or LoopConfig()
        self.recorder = recorder
        n = robot.n_units
        self._n = n
        self._dt = cfg.period_s
        self._start_q = None if start_q is None else np.asarray(start_q, float)
        self.reader = make_reader(robot, cfg)
        self.targets = Targets(
            robot,
            cfg.safety,
            setpoint_model(robot, cfg.pretension_N),
            period_s=cfg.period_s,
            ik_period_s=cfg.ik_period_s,
        )
        self.outputs = Outputs(backend, master, glove, cfg.glove_keepalive_s, recorder)
        self.safety = SafetyMonitor(cfg.safety, cfg.realtime, self.outputs.safe)
        self.estimator = make_estimator(robot, cfg)
        self._virtual = not cfg.realtime
        self.rt_priority = 0  # the loop thread's SCHED_FIFO priority in effect (realtime_thread)
        self._vclock = VirtualClock()
        self.clock: Callable[[], float] = self._vclock if self._virtual else time.monotonic
        self.stats = LoopStats()
        self._tick = 0
        self._render_state = RenderState()
        self._last_master: MasterInput | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._opened = False
        self.contact_ticks = np.zeros(n + 1, dtype=np.int64)  # index = contact unit, 0 none
        self.status_ticks: Counter[str] = Counter()  # ticks per estimate model_status
        self.max_torque_Nm = np.zeros(n)
        self.glove_on_ticks = np.zeros(6, dtype=np.int64)
        # history for the view: (H,) times and (H, N, 2) ΔM
        self._hist_t = np.zeros(cfg.history_len)
        self._hist_dM = np.zeros((cfg.history_len, n, 2))
        self._hist_k = 0
        self._snap_parts: tuple[Any, ...] | None = None
        self._setpoint_t: float | None = None  # the last tick that moved the command
        self._snap: tuple[Any, Snapshot] | None = None
        self.stages: list[tuple[str, Stage]] = [
            ("requests", self._stage_requests),
            ("master", self._stage_master),
            ("setpoint", self._stage_setpoint),
            ("sense", self._stage_sense),
            ("check", self._stage_check),
            ("estimate", self._stage_estimate),
            ("render", self._stage_render),
            ("glove", self._stage_glove),
            ("feedback", self._stage_feedback),
            ("record", self._stage_record),
            ("publish", self._stage_publish),
            ("background", self._stage_background),
        ]

    # -- life cycle --------------------------------------------------------------------------
    def open(self) -> Runtime:
        """Read the robot, warm the kernels, enable the robot and send the first set-point."""
        if self._opened:
            return self
        n = self._n
        state = self.backend.read()
        q_meas, tensions = self.reader.read(state)
        q0 = q_meas if self._start_q is None else self._start_q
        if q0.shape != (n, 2) or not np.all(np.isfinite(q0)):
            raise ValueError(f"start_q: expected finite ({n}, 2) values")
        self.targets.start(q0)
        self._warm_up(q_meas, tensions)
        # no estimator update here: the recorded estimates must be the estimator's whole
        # history (the log round-trips through ``cathsense estimate``)
        est = ContactEstimate(0.0, False, np.zeros((n, 2)), np.zeros(n), np.zeros(n, bool))
        self._snap = (None, self._snapshot_of(state, q_meas, tensions, est, None))
        self.backend.enable()
        self._opened = True
        self._send_setpoint(state.t_s)
        return self

    def _warm_up(self, q: FloatArray, tensions: FloatArray) -> None:
        """Run every kernel a tick uses once, on a throwaway estimator: loading numba's
        cache takes 0.1–0.5 s on a busy machine (compiling, on a fresh one, seconds), and
        at the first tick or the first contact that stall tripped the watchdog."""
        obs = self.reader.observer
        std = None  # the loop passes the drive observer's per-sample std where there is one
        if obs is not None:  # its compiled step, on a throwaway copy (it keeps a history)
            obs = copy.deepcopy(obs)
            theta = np.zeros(obs.params.inertia_kg_m2.shape)
            for k in range(3):
                std = obs.update(1e-3 * k, theta, theta).tension_std_N
        pressed = tensions.copy()
        pressed[-1, 0] += 5.0  # a contact on the tip unit: the solve paths too
        # the loop's estimator, then one building its Jacobians in the tick (the path of a
        # rescue); each past the onset and a Jacobian built over ticks (WARM_TICKS): on a
        # fresh numba cache the kernels of the std's weights and of the refresh test
        # compiled at the loop's first contact, a 1.2–1.7 s tick
        for cfg in (self.config, dataclasses.replace(self.config, realtime=False)):
            est = make_estimator(self.robot, cfg)
            est.update(q, tensions, 0.0, tension_std_N=std)
            for k in range(WARM_TICKS):
                out = est.update(q, pressed, 1e-3 * (k + 1), tension_std_N=std)
                est.background()
        torque = render_torque(out).torque_base_Nm if out.contact_unit else np.array([1e-3, 0, 0])
        render_step(self.config.render, RenderState(), [UnitTorque(self._n, torque, True)], 0.0)
        self.targets.warm()

    def close(self) -> None:
        """Stop, then hold the robot and switch the glove off."""
        self.stop()
        with contextlib.suppress(Exception):
            self.backend.hold(None)

    # -- public control ----------------------------------------------------------------------
    @property
    def fault(self) -> str | None:
        """The latched trip reason, or None."""
        return self.safety.fault

    @property
    def trips(self) -> list[tuple[float, str]]:
        """Every trip so far as (loop time, reason)."""
        return self.safety.trips

    @property
    def trip_wall_s(self) -> float:
        """time.monotonic() of the last trip."""
        return self.safety.trip_wall_s

    @property
    def q_target(self) -> FloatArray:
        """Where the operator wants the robot, (N, 2)."""
        return self.targets.q_target

    def estop(self, reason: str = "e-stop") -> None:
        """Request an emergency stop (thread-safe; acted on within one tick, or at once
        by the watchdog if the loop is stalled)."""
        self.safety.estop_request = reason

    def reset(self) -> None:
        """Clear a latched trip and resume (the robot re-enables, holding where it is).
        An e-stop still pressed on the master trips again on the next tick."""
        self.safety.reset_request = True

    def snapshot(self) -> Snapshot:
        parts = self._snap_parts
        cached = self._snap
        if cached is not None and cached[0] is parts:
            return cached[1]
        if parts is None:
            raise RuntimeError("runtime: no snapshot yet (open() first)")
        t, tick, q_target, q_meas, state, est, inp, glove, fb, fault, tensions, torque = parts
        trips = self.safety.trips
        snap = Snapshot(
            t_s=t,
            tick=tick,
            q_target=q_target.copy(),
            q_measured=q_meas,
            motor_rad=state.position_rad,
            torque_Nm=state.torque_Nm,
            tensions_N=tensions,
            estimate=est,
            glove=glove,
            feedback_torque_Nm=fb,
            fault=fault,
            held=state.held,
            master=inp,
            rendered_torque_Nm=torque,
            fault_t_s=trips[-1][0] if fault is not None and trips else None,
        )
        self._snap = (parts, snap)
        return snap

    def dM_history(self) -> tuple[FloatArray, FloatArray]:
        """(t (H,), ΔM (H, N, 2)) in time order, the newest last."""
        k, H = self._hist_k, self.config.history_len
        if k < H:
            return self._hist_t[:k].copy(), self._hist_dM[:k].copy()
        idx = (np.arange(H) + k) % H
        return self._hist_t[idx], self._hist_dM[idx]

    def summary(self) -> dict[str, Any]:
        """Loop statistics and what was detected (JSON-ready)."""
        cfg = self.config
        out = self.stats.summary(cfg.period_s, cfg.late_threshold_s)
        out["realtime"] = cfg.realtime
        out["rt_priority"] = self.rt_priority  # SCHED_FIFO's, 0: the normal scheduler
        return {
            "loop": out,
            "contact_ticks_per_unit": {
                str(u): int(self.contact_ticks[u]) for u in range(1, self._n + 1)
            },
            "max_torque_Nmm_per_unit": {
                str(u): float(self.max_torque_Nm[u - 1] * 1e3) for u in range(1, self._n + 1)
            },
            "glove_on_ticks": {
                name: int(c) for name, c in zip(MOTOR_NAMES, self.glove_on_ticks, strict=True)
            },
            "trips": [{"t_s": t, "reason": r} for t, r in self.trips],
            "fault": self.fault,
            "estimator": {
                "model_status_ticks": dict(self.status_ticks),
                "drive_model": self.reader.observer is not None,
            },
        }

    # -- running -----------------------------------------------------------------------------
    def run_for(self, duration_s: float, until: Callable[[], bool] | None = None) -> None:
        """Run ticks for ``duration_s`` (loop time) in this thread, or until ``until()``."""
        positive("duration_s", duration_s, zero_ok=True)
        self.open()
        self.safety.start_watchdog()
        try:
            self._run(duration_s, until)
        finally:
            self.safety.stop_watchdog()

    def start(self) -> None:
        """Run the loop in a thread until :meth:`stop`."""
        if self._thread is not None:
            raise RuntimeError("runtime: already started")
        self.open()
        self._stop.clear()
        self.safety.start_watchdog()
        self._thread = threading.Thread(
            target=self._run, args=(math.inf, None), name="cathsense-loop", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop thread (the robot holds, the glove goes off)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.safety.stop_watchdog()
        self.outputs.safe(self.fault)

    def _run(self, duration_s: float, until: Callable[[], bool] | None) -> None:
        cfg = self.config
        if not cfg.realtime:
            self._run_grid(duration_s, until)
            return
        with realtime_thread(cfg.pin_cpu0, cfg.rt_priority) as rt:
            self.rt_priority = rt["rt_priority"]
            self._run_grid(duration_s, until)

    def _run_grid(self, duration_s: float, until: Callable[[], bool] | None) -> None:
        cfg = self.config
        dt = self._dt
        t0 = self.clock()
        k = 0
        prev_start: float | None = None
        st = self.stats
        self.safety.last_tick_done = time.monotonic()
        while not self._stop.is_set():
            slot = t0 + k * dt
            if slot - t0 >= duration_s - 1e-12 or (until is not None and until()):
                break
            if cfg.realtime:
                wait_until(slot, cfg.spin_s)
            else:
                self._vclock.t = slot
                adv = getattr(self.backend, "advance", None)
                if adv is not None and k > 0:  # a sim backend built with clock=None
                    adv(dt)
            start = self.clock()
            lateness = start - slot
            st.ticks += 1
            if cfg.realtime:
                st.lateness.add(max(lateness, 0.0))
                if prev_start is not None:
                    st.period_error.add(abs(start - prev_start - dt))
                if lateness > cfg.late_threshold_s:
                    st.late += 1
            prev_start = start
            compute0 = time.perf_counter()
            self._step(start, lateness)
            compute = time.perf_counter() - compute0
            st.compute.add(compute)
            self.safety.last_tick_done = time.monotonic()
            if self.recorder is not None:
                self.recorder.loop_timing(
                    start,
                    self._tick,
                    dt if k == 0 else dt + lateness,
                    lateness > cfg.late_threshold_s,
                    compute,
                    lateness_s=lateness,
                )
            k += 1
            if cfg.realtime:
                behind = int((self.clock() - t0) / dt) - k
                if behind > 0:  # missed whole slots: skip them, do not queue
                    st.skipped += behind
                    k += behind

    def _snapshot_of(
        self,
        state: MotorState,
        q_meas: FloatArray,
        tensions: FloatArray,
        est: ContactEstimate,
        inp: MasterInput | None,
    ) -> Snapshot:
        return Snapshot(
            t_s=self.clock(),
            tick=self._tick,
            q_target=self.targets.q_target.copy(),
            q_measured=q_meas,
            motor_rad=state.position_rad,
            torque_Nm=state.torque_Nm,
            tensions_N=tensions,
            estimate=est,
            glove=self.outputs.glove_cmd,
            feedback_torque_Nm=self.outputs.feedback_Nm,
            fault=self.fault,
            held=state.held,
            master=inp,
        )


__all__ = [
    "FEEDBACK_MODES",
    "LoopConfig",
    "LoopStats",
    "Runtime",
    "SafetyConfig",
    "Snapshot",
    "Tick",
    "make_estimator",
    "setpoint_model",
]
