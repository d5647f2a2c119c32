"""One tick of the loop as stages: the :class:`Tick` record and the stage methods.

:class:`TickStages` holds the stage methods :class:`cathsense.runtime.loop.Runtime` lists
in ``Runtime.stages`` (the table in that module's docstring gives the order and what each
calls) and ``_step``, which runs them in order on a fresh :class:`Tick`; also the two
actions stages share with the life cycle (send the set-point, resume after a reset). It
is a mixin: ``Runtime`` builds every attribute declared below. Policy lives in the pieces
the stages call (safety, targets, sensing, outputs, estimation, render); a stage moves a
tick's values between them, counts what was detected and keeps the view's history and
snapshot parts.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cathsense.devices.master.base import MasterDevice, MasterInput
from cathsense.devices.robot.base import MotorState, RobotBackend
from cathsense.estimation import ContactEstimate, ContactEstimator
from cathsense.io.recording import estimate_payload
from cathsense.render import (
    ALL_OFF,
    GloveCommand,
    RenderState,
    UnitTorque,
    torque_feedback,
)
from cathsense.render import step as render_step
from cathsense.render.policy import render_torque
from cathsense.runtime.config import LoopConfig
from cathsense.runtime.outputs import Outputs
from cathsense.runtime.safety import SafetyMonitor
from cathsense.runtime.sensing import JointReader
from cathsense.runtime.targets import Targets
from cathsense.runtime.timing import LoopStats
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


class TickStages:
    """The stages of one tick and ``_step`` (a mixin of :class:`~cathsense.runtime.loop.Runtime`).

    The attributes below are those the stages read and write; ``Runtime.__init__`` sets
    them all.
    """

    stages: list[tuple[str, Stage]]
    config: LoopConfig
    backend: RobotBackend
    master: MasterDevice
    recorder: Any
    reader: JointReader
    targets: Targets
    outputs: Outputs
    safety: SafetyMonitor
    estimator: ContactEstimator
    clock: Callable[[], float]
    stats: LoopStats
    contact_ticks: np.ndarray
    status_ticks: Counter[str]
    max_torque_Nm: FloatArray
    glove_on_ticks: np.ndarray
    _tick: int
    _render_state: RenderState
    _last_master: MasterInput | None
    _setpoint_t: float | None
    _hist_t: FloatArray
    _hist_dM: FloatArray
    _hist_k: int
    _snap_parts: tuple[Any, ...] | None

    def _step(self, t: float, lateness: float) -> None:
        tick = Tick(t, lateness)
        for _, stage in self.stages:
            stage(tick)

    def _stage_requests(self, tick: Tick) -> None:
        self.safety.take_requests(tick.t, self._resume)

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

    def _stage_background(self, tick: Tick) -> None:
        # the estimator's deferred work (a slice of a rod Jacobian being built), once the
        # tick's outputs are out: off the torque-to-glove path
        self.estimator.background()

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


__all__ = ["Stage", "Tick", "TickStages"]
