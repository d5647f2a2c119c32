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
    publish    (here)                 the view's snapshot and ΔM history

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
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cathsense.devices.glove.base import GloveDevice
from cathsense.devices.master.base import MasterDevice, MasterInput
from cathsense.devices.robot.base import MotorState, RobotBackend
from cathsense.estimation import ContactEstimate
from cathsense.io.recording import estimate_payload
from cathsense.render import (
    ALL_OFF,
    MOTOR_NAMES,
    GloveCommand,
    RenderState,
    UnitTorque,
    torque_feedback,
)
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
from cathsense.runtime.targets import Targets, setpoint_model
from cathsense.runtime.timing import LoopStats, VirtualClock, realtime_thread, wait_until
from cathsense.util.types import FloatArray


@dataclass
class Tick:
    """What one tick's stages hand on to each other (a fresh record every tick).

    t: loop time of the tick; lateness: behind its slot (s); inp: the master input;
    state: the motor sample; q (N, 2), tensions (N, 3): what the estimator reads;
    t_sample: perf_counter at the sample (for the torque-to-glove latency); est: the
    estimate; torque: (3,) the rendered torque; cmd: the glove command.
    """

    t: float
    lateness: float
    inp: MasterInput | None = None
    state: MotorState | None = None
    q: FloatArray | None = None
    tensions: FloatArray | None = None
    tension_std: FloatArray | None = None
    t_sample: float = 0.0
    est: ContactEstimate | None = None
    torque: FloatArray | None = None
    cmd: GloveCommand = ALL_OFF


Stage = Callable[[Tick], None]


class Runtime:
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
        est = make_estimator(self.robot, self.config)
        est.update(q, tensions, 0.0)
        pressed = tensions.copy()
        pressed[-1, 0] += 5.0  # a contact on the tip unit: the solve paths too
        for k in range(est.config.debounce + 1):
            out = est.update(q, pressed, 1e-3 * (k + 1))
        torque = render_torque(out).torque_base_Nm if out.contact_unit else np.array([1e-3, 0, 0])
        render_step(self.config.render, RenderState(), [UnitTorque(self._n, torque, True)], 0.0)
        self.targets.theta_for(self.targets.q_cmd)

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
        with realtime_thread(cfg.pin_cpu0) if cfg.realtime else contextlib.nullcontext():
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

    # -- one tick: the stages ----------------------------------------------------------------
    def _step(self, t: float, lateness: float) -> None:
        tick = Tick(t, lateness)
        for _, stage in self.stages:
            stage(tick)

    def _stage_requests(self, tick: Tick) -> None:
        if self.safety.take_requests(tick.t):
            self._resume(tick.t)

    def _stage_master(self, tick: Tick) -> None:
        safety = self.safety
        try:
            inp = self.master.read()
        except Exception as exc:
            inp = None
            safety.trip(tick.t, f"master lost: {type(exc).__name__}: {exc}")
        tick.inp = inp
        if inp is None:
            return
        if inp.estop:
            safety.trip(tick.t, "e-stop (master)")
        changed = _changed(self._last_master, inp)
        if self.recorder is not None and changed:
            self.recorder.master_input(inp)
        self._last_master = inp
        # an unchanged joint-mode input maps to the same target: skip the work
        if safety.fault is None and (changed or not self.targets.target_done):
            self.targets.update(inp, tick.t)

    def _stage_setpoint(self, tick: Tick) -> None:
        if self.safety.fault is None:
            last, self._setpoint_t = self._setpoint_t, tick.t
            self.targets.step(None if last is None else tick.t - last)
            self._send_setpoint(tick.t)

    def _send_setpoint(self, t: float) -> None:
        theta, new = self.targets.setpoint()
        if theta is None:
            self.safety.trip(t, "set-point: non-finite motor angle (not sent)")
            return
        if new and self.recorder is not None:
            self.recorder.setpoint(t, theta, self.targets.q_cmd)
        with self.outputs.lock:
            self.backend.command(theta)

    def _stage_sense(self, tick: Tick) -> None:
        with self.outputs.lock:
            state = self.backend.read()
        tick.t_sample = time.perf_counter()
        tick.state = state
        tick.q, tick.tensions, tick.tension_std = self.reader.observe(state)

    def _stage_check(self, tick: Tick) -> None:
        assert tick.state is not None and tick.tensions is not None
        self.safety.check_robot(tick.state, tick.t)
        self.safety.check_tensions(tick.tensions, tick.t)

    def _stage_estimate(self, tick: Tick) -> None:
        assert tick.q is not None and tick.tensions is not None
        est = self.estimator.update(tick.q, tick.tensions, tick.t, tension_std_N=tick.tension_std)
        tick.est = est
        self.contact_ticks[est.contact_unit] += 1
        self.status_ticks[est.model_status] += 1

    def _stage_render(self, tick: Tick) -> None:
        est = tick.est
        assert est is not None
        c = est.contact_unit
        # one policy (cathsense.render.policy): the torque about o_(c−1) where observable,
        # else the c = 1 bound; the presence floor is inside render.step
        torque = render_torque(est).torque_base_Nm
        tick.torque = torque
        if c:
            mag = math.sqrt(float(torque @ torque))
            if mag > self.max_torque_Nm[c - 1]:
                self.max_torque_Nm[c - 1] = mag
        units = [UnitTorque(c, torque, True)] if c else []
        self._render_state, cmd = render_step(self.config.render, self._render_state, units, tick.t)
        if self.safety.fault is not None or self.config.feedback in ("torque", "none"):
            cmd = ALL_OFF
        tick.cmd = cmd

    def _stage_glove(self, tick: Tick) -> None:
        out, safety = self.outputs, self.safety
        sent, err = out.send_glove(tick.cmd, tick.t)
        if sent:
            self.stats.latency.add(time.perf_counter() - tick.t_sample)
        elif err is not None and out.glove_down_since is not None:
            down = tick.t - out.glove_down_since
            if err != "link down" or down >= self.config.safety.watchdog_s:
                safety.trip(
                    tick.t, f"glove lost: {err}" + (f" for {down * 1e3:.0f} ms" if down else "")
                )
        for ch, a in enumerate(tick.cmd.amplitude):
            if a > 0:
                self.glove_on_ticks[ch] += 1

    def _stage_feedback(self, tick: Tick) -> None:
        cfg, out = self.config, self.outputs
        est = tick.est
        assert est is not None and tick.torque is not None
        if cfg.feedback in ("torque", "both") and self.safety.fault is None and est.contact_unit:
            fb = torque_feedback(
                tick.torque, cfg.torque_feedback_gain, cfg.master_max_torque_Nm
            ).torque_Nm
            if not np.array_equal(fb, out.feedback_Nm):
                out.feedback(fb, tick.t)
        elif out.feedback_Nm.any():  # back to zero once
            out.feedback(np.zeros(3), tick.t)

    def _stage_record(self, tick: Tick) -> None:
        rec = self.recorder
        if rec is None:
            return
        est = tick.est
        assert est is not None and tick.state is not None
        rec.motor_state(tick.state)
        rec.tensions(tick.t, tick.tensions)
        rec.estimate(tick.t, estimate_payload(est, tick.torque if est.contact_unit else None))

    def _stage_publish(self, tick: Tick) -> None:
        cfg = self.config
        est = tick.est
        assert est is not None
        k = self._tick
        if k % cfg.history_every == 0:
            h = (k // cfg.history_every) % cfg.history_len
            self._hist_t[h] = tick.t
            self._hist_dM[h] = est.dM
            self._hist_k = k // cfg.history_every + 1
        self._tick += 1
        # the view reads a snapshot at tens of Hz: keep the parts, build it on demand
        # (one assignment: a reader in another thread sees one tick's parts)
        self._snap_parts = (
            self.clock(),
            self._tick,
            self.targets.q_target,
            tick.q,
            tick.state,
            est,
            tick.inp,
            self.outputs.glove_cmd,
            self.outputs.feedback_Nm,
            self.safety.fault,
            tick.tensions,
            tick.torque,
        )

    # -- reset -------------------------------------------------------------------------------
    def _resume(self, t: float) -> None:
        """After a cleared trip: re-enable and hold where the robot is (Targets.resume_from)."""
        self._render_state = RenderState()
        self._setpoint_t = None
        self.outputs.glove_down_since = None
        with self.outputs.lock:
            self.backend.enable()
            state = self.backend.read()
        theta = state.position_rad
        if not np.all(np.isfinite(theta)):
            self.safety.trip(t, "reset: non-finite motor angles (robot still held)")
            return
        q_meas, _ = self.reader.read(state)
        self.targets.resume_from(theta, q_meas)
        self.reader.reset()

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


def _changed(prev: MasterInput | None, inp: MasterInput) -> bool:
    if prev is None:
        return True
    if (prev.mode, prev.selected_unit, prev.clutch, prev.estop) != (
        inp.mode,
        inp.selected_unit,
        inp.clutch,
        inp.estop,
    ):
        return True
    if prev.joint_target != inp.joint_target:
        return True
    a, b = prev.tip_target_m, inp.tip_target_m
    if a is None or b is None:
        return (a is None) != (b is None)
    return not np.array_equal(a, b)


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
