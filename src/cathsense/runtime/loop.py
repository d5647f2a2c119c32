"""The teleoperation loop: master → robot → estimator → glove, at a fixed rate.

One tick (default 1 kHz)::

    master.read()                       → target (joint mode: the selected unit's α, β;
                                          task mode: a tip target through IK), relative
                                          to the clutch anchor × motion_scale, rate- and
                                          joint-limited
    target q → motor set-points θ       (cable-stretch compensated: θ = motor_angles(q,
                                          T_free(q)), T_free from the quasi-static model)
    backend.command(θ); backend.read()  → motor angles and torques
    torques → tensions, angles → q      (T = η·G·τ/ρ; q = joints_from_motor_angles(θ, T),
                                          the same maps as ``cathsense estimate``)
    estimator.update(q, T)              → contact unit and torque in {0}
    render.step(...) → glove.send(...)  (and −k·N to the master in the torque condition)
    recorder                            (every signal, see cathsense.io.recording)

Timing: ticks are scheduled on a fixed grid t0 + k·Δt (sleep, then a short spin); a tick
that starts more than ``late_threshold_s`` after its slot is late; whole missed slots are
skipped, not queued. Period error, lateness, compute time and the latency from the torque
sample to the glove command go into histograms (1 µs bins) and ring buffers.

Safety (every trip latches until :meth:`Runtime.reset`): the glove goes all-off, the robot
holds (``backend.hold(reason)``), no set-points are sent, the master's feedback is zeroed.
Trips: e-stop from the master (its ``estop`` flag) or :meth:`Runtime.estop` (GUI, API);
watchdog — a separate thread trips when no tick has completed for ``watchdog_s`` (the loop
or a device call stalled); robot feedback that stops advancing for ``watchdog_s``; a
master that raises (device lost); a glove link down for ``watchdog_s``; a robot fault;
a measured tension above ``tension_limit_N``. Nothing non-finite reaches a motor or the
glove: set-points are checked before ``command`` and GloveCommand refuses NaN.

Without ``realtime`` the loop runs on a virtual clock (the sim backend is advanced by Δt
per tick, no sleeping): headless runs and tests faster than real time; timing figures
then describe compute only.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from cathsense.devices.glove.base import GloveDevice
from cathsense.devices.master.base import MasterDevice, MasterInput
from cathsense.devices.robot.base import MotorState, RobotBackend
from cathsense.estimation import ContactEstimate, ContactEstimator, EstimatorConfig
from cathsense.io.recording import estimate_payload
from cathsense.kinematics import (
    cable_stretch,
    forward,
    inverse,
    motor_angles,
    pulls_from_motor_angles,
    pulls_from_uv,
    q_from_uv,
    uv_from_pulls,
    uv_from_q,
)
from cathsense.render import (
    ALL_OFF,
    GloveCommand,
    RenderSettings,
    RenderState,
    UnitTorque,
    torque_feedback,
)
from cathsense.render import step as render_step
from cathsense.robot import Robot
from cathsense.runtime.refiner import Refiner, render_torque
from cathsense.statics import QuasiStaticModel
from cathsense.statics.quasistatic import cumulative_to_unit

FloatArray = NDArray[np.float64]
Feedback = Literal["vibrotactile", "torque", "both", "none"]
FEEDBACK_MODES: tuple[str, ...] = ("vibrotactile", "torque", "both", "none")
# After a reset the held motor angles' remainder fades at this rate: 20 µrad per 1 ms tick
# is k_p·δ ≈ 2 mN·m of the sim drive's position loop (≈ 0.4 N of cable tension).
RESET_OFFSET_RATE_RAD_S = 0.02


def _positive(name: str, v: float, zero_ok: bool = False) -> None:
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise ValueError(f"{name}: must be finite and {'>=' if zero_ok else '>'} 0, got {v!r}")


@dataclass(frozen=True)
class SafetyConfig:
    """watchdog_s: stall time before the safe state; motion_scale: robot motion per master
    motion; max_joint_speed_rad_s: rate limit of the target in (u, v); beta_margin_rad:
    joint limit β ≤ β_max − margin; tension_limit_N: trip above this measured tension."""

    watchdog_s: float = 0.15
    motion_scale: float = 1.0
    max_joint_speed_rad_s: float = 0.5
    beta_margin_rad: float = 0.0
    tension_limit_N: float = 60.0

    def __post_init__(self) -> None:
        _positive("watchdog_s", self.watchdog_s)
        _positive("motion_scale", self.motion_scale)
        _positive("max_joint_speed_rad_s", self.max_joint_speed_rad_s)
        _positive("beta_margin_rad", self.beta_margin_rad, zero_ok=True)
        _positive("tension_limit_N", self.tension_limit_N)


def _make_estimator(robot: Robot, config: LoopConfig) -> ContactEstimator:
    """The loop's estimator: the model baseline, or a calibration file's baseline and
    friction compensation (``cathsense calibrate``) when ``config.calibration_path`` is set."""
    est_cfg = EstimatorConfig(
        tension_noise_N=config.tension_noise_N, solve_point=config.solve_point
    )
    if config.calibration_path is None:
        return ContactEstimator(robot, est_cfg, baseline="model")
    from cathsense.estimation.calibration import load_calibration

    cal = load_calibration(config.calibration_path)
    return ContactEstimator(
        robot,
        est_cfg,
        baseline="calibrated",
        calibration=cal.baseline(robot),
        friction=cal.friction_compensation(),
    )


def setpoint_model(robot: Robot, pretension_N: float) -> QuasiStaticModel:
    """The model behind the motor set-points, with the loop's pretension policy."""
    return QuasiStaticModel(robot, min_tension=max(robot.cables.min_tension, pretension_N))


class _SetpointMap:
    """θ(q) = motor_angles(q, T_free(q)) of ``model`` as two linear maps in (u, v).

    In free space without gravity both the cable pulls and the tension differences the
    balance needs are linear in (u, v) (PHYSICS.md §2–4); only the pretension policy
    (T = D − min_j D + T_min per unit) is not. So θ = P·uv + c ⊙ T with P, D (3N, 2N)
    and c (N, 3) the stretch per newton in motor radians: ~5 µs instead of ~100 µs
    through the general functions, equal to them to rounding. ``None`` from
    :meth:`build` when the model has loads (gravity): then the general path is used.
    """

    def __init__(self, robot: Robot, model: QuasiStaticModel) -> None:
        n = robot.n_units
        ppr = robot.actuation.pull_per_rad
        basis = np.eye(2 * n).reshape(2 * n, n, 2)  # unit vectors in uv
        self._P = (pulls_from_uv(robot, basis) / ppr).reshape(2 * n, 3 * n).T
        k = (robot.bending_stiffness / robot.lengths)[:, None]
        M = cumulative_to_unit(k * np.stack([-basis[..., 1], basis[..., 0]], axis=-1))
        phi = robot.hole_angles
        dirs = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)  # (N, 3, 2)
        diff = (2.0 / (3.0 * robot.hole_radii))[:, None] * np.einsum("njc,...nc->...nj", dirs, M)
        self._D = diff.reshape(2 * n, 3 * n).T
        self._c = cable_stretch(robot, np.ones((n, 3))) / ppr
        self._e = 1.0 / robot.cables.axial_stiffness  # strain per N of tension
        self._t_min = robot.cables.min_tension if model.min_tension is None else model.min_tension
        self._n = n
        self._uv = np.empty((n, 2))

    @classmethod
    def build(cls, robot: Robot, model: QuasiStaticModel) -> _SetpointMap | None:
        return None if model.all_loads() else cls(robot, model)

    def __call__(self, q: FloatArray) -> FloatArray:
        """Motor angles (N, 3) for joint variables q (N, 2)."""
        uv = self._uv
        uv[:, 0] = q[:, 1] * np.cos(q[:, 0])
        uv[:, 1] = q[:, 1] * np.sin(q[:, 0])
        x = uv.reshape(-1)
        d = (self._D @ x).reshape(self._n, 3)
        T = d - d.min(axis=1, keepdims=True) + self._t_min
        # the wound length w solves s = w − (ℓ_free − w)·T/EA (kinematics.driving)
        theta: FloatArray = ((self._P @ x).reshape(self._n, 3) + self._c * T) / (1.0 + self._e * T)
        return theta


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the loop (see the module docstring).

    rate_Hz: tick rate of estimator and renderer; realtime: wall clock (else virtual);
    late_threshold_s: a tick starting later than this after its slot is late;
    feedback: which condition renders the estimate (glove, master torque, both, none);
    torque_feedback_gain, master_max_torque_Nm: the torque condition's −k·N and limit;
    glove_keepalive_s: resend an unchanged glove command this often;
    tension_noise_N: the estimator's noise model; solve_point: force-and-point solve
    every tick (off by default: the 1 kHz budget); ik_period_s: task-mode IK rate;
    spin_s: busy-wait this long before a slot (sleep is coarse);
    history_every: ticks per sample of the ΔM history the view plots;
    pretension_N: the slackest cable's tension in the set-points (at least the robot's
    min_tension): an elastic plant needs a margin so model error never slackens a cable
    (the demo's Cosserat plant uses 5 N);
    pin_cpu0: in real time, keep the loop thread on CPU 0 (the plant and recorder
    workers stay off it); helps on a quiet machine, hurts when other work loads CPU 0.
    refine: "rod" re-solves the estimate on the rod model in a worker process and corrects
    the rendered torque with it (cathsense.runtime.refiner), at most refine_rate_Hz times
    per second, each correction used for refine_max_age_s.
    """

    rate_Hz: float = 1000.0
    realtime: bool = True
    late_threshold_s: float = 1e-3
    feedback: Feedback = "vibrotactile"
    torque_feedback_gain: float = 1.0
    master_max_torque_Nm: float = 0.3
    glove_keepalive_s: float = 0.02
    tension_noise_N: float = 0.08
    solve_point: bool = False
    ik_period_s: float = 0.01
    spin_s: float = 3e-4
    history_every: int = 10
    history_len: int = 1000
    pretension_N: float = 0.0
    calibration_path: str | None = None
    pin_cpu0: bool = False
    refine: str = "none"
    refine_max_age_s: float = 0.25
    refine_rate_Hz: float = 10.0
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    render: RenderSettings = field(
        default_factory=lambda: RenderSettings(
            calibration=_default_calibration(), saturation_Nmm=60.0
        )
    )

    def __post_init__(self) -> None:
        _positive("rate_Hz", self.rate_Hz)
        _positive("late_threshold_s", self.late_threshold_s)
        _positive("glove_keepalive_s", self.glove_keepalive_s)
        _positive("tension_noise_N", self.tension_noise_N)
        _positive("ik_period_s", self.ik_period_s, zero_ok=True)
        _positive("spin_s", self.spin_s, zero_ok=True)
        _positive("torque_feedback_gain", self.torque_feedback_gain, zero_ok=True)
        _positive("master_max_torque_Nm", self.master_max_torque_Nm)
        if self.refine not in ("none", "rod"):
            raise ValueError(f"refine: expected 'none' or 'rod', got {self.refine!r}")
        if not self.refine_rate_Hz > 0:
            raise ValueError(f"refine_rate_Hz: must be > 0, got {self.refine_rate_Hz}")
        if not self.refine_max_age_s > 0:
            raise ValueError(f"refine_max_age_s: must be > 0, got {self.refine_max_age_s}")
        if self.feedback not in FEEDBACK_MODES:
            raise ValueError(f"feedback: expected one of {FEEDBACK_MODES}, got {self.feedback!r}")
        if self.history_every < 1 or self.history_len < 2:
            raise ValueError("history_every: must be >= 1 and history_len >= 2")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_Hz


def _default_calibration() -> Any:
    from cathsense.render import Calibration, MotorCalibration

    # 2 N·mm: ~10× the estimator's noise floor on the article robot, below the article's
    # disengagement torques (tens of N·mm)
    return Calibration(motors=(MotorCalibration(threshold_Nmm=2.0),) * 6)


# --- statistics -----------------------------------------------------------------------------


class _Hist:
    """Cumulative histogram with 1 µs bins up to ``max_s`` (last bin: overflow)."""

    def __init__(self, max_s: float = 0.05) -> None:
        self.counts = np.zeros(int(max_s * 1e6) + 1, dtype=np.int64)
        self.n = 0
        self.max = 0.0

    def add(self, x_s: float) -> None:
        k = int(x_s * 1e6)
        self.counts[min(max(k, 0), len(self.counts) - 1)] += 1
        self.n += 1
        if x_s > self.max:
            self.max = x_s

    def quantile(self, p: float) -> float:
        if self.n == 0:
            return 0.0
        c = np.cumsum(self.counts)
        return (int(np.searchsorted(c, p * self.n)) + 0.5) * 1e-6

    def fraction_below(self, x_s: float) -> float:
        if self.n == 0:
            return 1.0
        k = min(int(x_s * 1e6), len(self.counts))
        return float(self.counts[:k].sum()) / self.n

    def summary(self) -> dict[str, float]:
        return {
            "median_ms": self.quantile(0.5) * 1e3,
            "p99_ms": self.quantile(0.99) * 1e3,
            "max_ms": self.max * 1e3,
        }


@dataclass
class LoopStats:
    """Timing of the loop so far (histograms of the whole run)."""

    ticks: int = 0
    late: int = 0
    skipped: int = 0
    period_error: _Hist = field(default_factory=_Hist)
    lateness: _Hist = field(default_factory=_Hist)
    compute: _Hist = field(default_factory=_Hist)
    latency: _Hist = field(default_factory=_Hist)

    def summary(self, period_s: float, late_threshold_s: float) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "rate_Hz": 1.0 / period_s,
            "late_ticks": self.late,
            "late_fraction": self.late / self.ticks if self.ticks else 0.0,
            "skipped_slots": self.skipped,
            "within_1ms_fraction": self.lateness.fraction_below(1e-3),
            "period_error_ms": self.period_error.summary(),
            "lateness_ms": self.lateness.summary(),
            "compute_ms": self.compute.summary(),
            "torque_to_glove_latency_ms": self.latency.summary(),
            "late_threshold_ms": late_threshold_s * 1e3,
        }


@dataclass(frozen=True)
class Snapshot:
    """The loop's latest state for the view (replaced, never mutated, every tick).

    q_target, q_measured: (N, 2); motor_rad, torque_Nm, tensions_N: (N, 3); estimate;
    glove: the command sent; feedback_torque_Nm: (3,) to the master; fault: the latched
    trip reason or None; held: robot holding; master: the last input.
    """

    t_s: float
    tick: int
    q_target: FloatArray
    q_measured: FloatArray
    motor_rad: FloatArray
    torque_Nm: FloatArray
    tensions_N: FloatArray
    estimate: ContactEstimate
    glove: GloveCommand
    feedback_torque_Nm: FloatArray
    fault: str | None
    held: bool
    master: MasterInput | None


# --- the loop ------------------------------------------------------------------------------


class Runtime:
    """The teleoperation loop over a robot backend, a master device and a glove.

    robot: the description the models use; backend: opened RobotBackend (enabled here);
    master, glove: opened devices (glove may be None); recorder: a
    :class:`cathsense.io.recording.Recorder` or None; start_q: (N, 2) initial target
    (default: what the robot reads now).

    Use :meth:`run_for` (blocking, in this thread) or :meth:`start` / :meth:`stop`
    (a loop thread). The watchdog thread runs in both cases.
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
        self.config = config or LoopConfig()
        self.recorder = recorder
        n = robot.n_units
        self._n = n
        self._dt = self.config.period_s
        self._model = setpoint_model(robot, self.config.pretension_N)
        self._setpoint_map = _SetpointMap.build(robot, self._model)
        self.estimator = _make_estimator(robot, self.config)
        self.refiner: Refiner | None = None
        self.refined_ticks = 0
        if self.config.refine == "rod":
            src = robot.source if os.path.isfile(robot.source) else robot.name
            self.refiner = Refiner(
                src,
                self.config.tension_noise_N,
                max_age_s=self.config.refine_max_age_s,
                rate_Hz=self.config.refine_rate_Hz,
            )
        self._beta_lim = np.maximum(robot.beta_max - self.config.safety.beta_margin_rad, 0.0)
        # θ, T → uv is linear (PHYSICS.md §2 with stretch): precompute the two maps; they
        # equal joints_from_motor_angles to rounding (tested).
        basis = np.eye(3 * n).reshape(3 * n, n, 3)
        self._A_theta = (
            uv_from_pulls(robot, pulls_from_motor_angles(robot, basis)).reshape(3 * n, 2 * n).T
        )
        self._A_T = uv_from_pulls(robot, cable_stretch(robot, basis)).reshape(3 * n, 2 * n).T
        self._e = 1.0 / robot.cables.axial_stiffness
        self._t_from_tau = (
            robot.actuation.efficiency * robot.actuation.gear_ratio / (robot.actuation.drum_radius)
        )
        self._virtual = not self.config.realtime
        self._vt = 0.0
        self.clock: Callable[[], float] = (lambda: self._vt) if self._virtual else time.monotonic
        # state
        self.stats = LoopStats()
        self.fault: str | None = None
        self.trips: list[tuple[float, str]] = []
        self._tick = 0
        self._render_state = RenderState()
        self._glove_cmd: GloveCommand = ALL_OFF
        self._glove_sent_t = -math.inf
        self._glove_down_since: float | None = None
        self._last_feedback = np.zeros(3)
        self._last_master: MasterInput | None = None
        self._anchor: tuple[Any, ...] | None = None
        self._anchor_key: tuple[Any, ...] | None = None
        self._target_done = False  # the last input's target is in q_target
        self._cmd_reached: FloatArray | None = None  # the q_target that q_cmd has reached
        self._ik_t = -math.inf
        self._ik_q: FloatArray | None = None
        self._setpoint_q: FloatArray | None = None
        self._setpoint_theta: FloatArray | None = None
        self._setpoint_q_obj: FloatArray | None = None
        self._setpoint_finite = True
        self._sp_offset: FloatArray | None = None  # set-point offset (N, 3) after a reset
        self._robot_t_last: float | None = None
        self._robot_t_changed = 0.0
        self._last_tick_done = time.monotonic()
        self._dev_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wd_thread: threading.Thread | None = None
        self._estop_request: str | None = None
        self._reset_request = False
        self.contact_ticks = np.zeros(n + 1, dtype=np.int64)  # index = contact unit, 0 none
        self.max_torque_Nm = np.zeros(n)
        self.glove_on_ticks = np.zeros(6, dtype=np.int64)
        # history for the view: (H,) times and (H, N, 2) ΔM
        self._hist_t = np.zeros(self.config.history_len)
        self._hist_dM = np.zeros((self.config.history_len, n, 2))
        self._hist_k = 0
        state = backend.read()
        self._state = state
        q0 = self._measured_q(state)[0] if start_q is None else np.asarray(start_q, float)
        if q0.shape != (n, 2) or not np.all(np.isfinite(q0)):
            raise ValueError(f"start_q: expected finite ({n}, 2) values")
        self.q_target = q0.copy()
        self._q_cmd = q0.copy()
        # no estimator update here: the recorded estimates must be the estimator's whole
        # history (the log round-trips through ``cathsense estimate``)
        est = ContactEstimate(0.0, False, np.zeros((n, 2)), np.zeros(n), np.zeros(n, bool))
        self._snap_parts: tuple[Any, ...] | None = None
        first = self._snapshot(state, self._measured_q(state)[0], est, None)
        self._snap: tuple[Any, Snapshot] | None = (None, first)
        backend.enable()
        self._send_setpoint(state.t_s)

    # -- public control ----------------------------------------------------------------------
    def estop(self, reason: str = "e-stop") -> None:
        """Request an emergency stop (thread-safe; acted on within one tick, or at once
        by the watchdog if the loop is stalled)."""
        self._estop_request = reason

    def reset(self) -> None:
        """Clear a latched trip and resume (the robot re-enables, holding where it is).
        An e-stop still pressed on the master trips again on the next tick."""
        self._reset_request = True

    def snapshot(self) -> Snapshot:
        parts = self._snap_parts
        cached = self._snap
        if cached is not None and cached[0] is parts:
            return cached[1]
        if parts is None:
            raise RuntimeError("runtime: no snapshot yet")
        t, tick, q_target, q_meas, state, est, inp, glove, fb, fault, tensions = parts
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
                name: int(c) for name, c in zip(_motor_names(), self.glove_on_ticks, strict=True)
            },
            "trips": [{"t_s": t, "reason": r} for t, r in self.trips],
            "fault": self.fault,
            "refine": None
            if self.refiner is None
            else {
                "model": cfg.refine,
                "refinements": self.refiner.count,
                "corrected_ticks": self.refined_ticks,
                "last_compute_ms": None
                if self.refiner.latest is None
                else 1e3 * self.refiner.latest.compute_s,
            },
        }

    # -- running -----------------------------------------------------------------------------
    def run_for(self, duration_s: float, until: Callable[[], bool] | None = None) -> None:
        """Run ticks for ``duration_s`` (loop time) in this thread, or until ``until()``."""
        _positive("duration_s", duration_s, zero_ok=True)
        self._start_watchdog()
        try:
            self._run(duration_s, until)
        finally:
            self._stop_watchdog()

    def start(self) -> None:
        """Run the loop in a thread until :meth:`stop`."""
        if self._thread is not None:
            raise RuntimeError("runtime: already started")
        self._stop.clear()
        self._start_watchdog()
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
        self._stop_watchdog()
        self._safe_outputs()

    def close(self) -> None:
        """Stop, then hold the robot and switch the glove off."""
        self.stop()
        with contextlib.suppress(Exception):
            self.backend.hold(None)
        if self.refiner is not None:
            self.refiner.close()

    def _run(self, duration_s: float, until: Callable[[], bool] | None) -> None:
        cfg = self.config
        dt = self._dt
        if cfg.realtime:
            old_switch = sys.getswitchinterval()
            # other Python threads (view, watchdog) must hand over the GIL within a tick
            sys.setswitchinterval(min(old_switch, 1e-4))
            old_cpus = _pin_to_cpu0() if cfg.pin_cpu0 else None
        t0 = self.clock()
        k = 0
        prev_start: float | None = None
        self._last_tick_done = time.monotonic()
        try:
            while not self._stop.is_set():
                slot = t0 + k * dt
                if slot - t0 >= duration_s - 1e-12 or (until is not None and until()):
                    break
                if cfg.realtime:
                    self._wait_until(slot)
                else:
                    self._vt = slot
                    adv = getattr(self.backend, "advance", None)
                    if adv is not None and k > 0:  # a sim backend built with clock=None
                        adv(dt)
                start = self.clock()
                lateness = start - slot
                st = self.stats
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
                self._last_tick_done = time.monotonic()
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
        finally:
            if cfg.realtime:
                sys.setswitchinterval(old_switch)
                _unpin(old_cpus)

    def _wait_until(self, slot: float) -> None:
        spin = self.config.spin_s
        while True:
            left = slot - time.monotonic()
            if left <= 0:
                return
            if left > spin:
                time.sleep(left - spin)
            # the last stretch: yield the GIL but do not sleep (sleep overshoots ~60 µs)
            elif left > 0:
                time.sleep(0)

    # -- watchdog ----------------------------------------------------------------------------
    def _start_watchdog(self) -> None:
        if self._wd_thread is not None or not self.config.realtime:
            return
        # A full collection walks every object the imports made (numba, scipy, viser):
        # tens of ms, at any tick. Collected once now and frozen, they are never walked
        # again; the loop's own garbage is young and acyclic (freed by reference counting
        # or in cheap young collections). Undone when the loop ends.
        gc.collect()
        gc.freeze()
        self._last_tick_done = time.monotonic()
        self._wd_stop = threading.Event()
        self._wd_thread = threading.Thread(
            target=self._watchdog, name="cathsense-watchdog", daemon=True
        )
        self._wd_thread.start()

    def _stop_watchdog(self) -> None:
        if self._wd_thread is not None:
            self._wd_stop.set()
            self._wd_thread.join(timeout=2.0)
            self._wd_thread = None
            gc.unfreeze()

    def _watchdog(self) -> None:
        limit = self.config.safety.watchdog_s
        poll = limit / 10.0
        while not self._wd_stop.wait(poll):
            stalled = time.monotonic() - self._last_tick_done
            if self.fault is None and stalled > limit:
                self._trip(time.monotonic(), f"watchdog: no tick for {stalled * 1e3:.0f} ms")
            elif self._estop_request is not None and self.fault is None and stalled > poll:
                self._trip(time.monotonic(), self._estop_request)

    # -- one tick ----------------------------------------------------------------------------
    def _step(self, t: float, lateness: float) -> None:
        cfg = self.config
        if self._reset_request:
            self._reset_request = False
            self._do_reset(t)
        if self._estop_request is not None and self.fault is None:
            self._trip(t, self._estop_request)
        # master
        inp: MasterInput | None
        try:
            inp = self.master.read()
        except Exception as exc:
            inp = None
            if self.fault is None:
                self._trip(t, f"master lost: {type(exc).__name__}: {exc}")
        if inp is not None:
            if inp.estop and self.fault is None:
                self._trip(t, "e-stop (master)")
            changed = _changed(self._last_master, inp)
            if self.recorder is not None and changed:
                self.recorder.master_input(inp)
            self._last_master = inp
            # an unchanged joint-mode input maps to the same target: skip the work
            if self.fault is None and (changed or not self._target_done):
                self._update_target(inp, t)
        # set-points
        if self.fault is None:
            if self.q_target is not self._cmd_reached:
                self._rate_limit()
            self._send_setpoint(t)
        # robot feedback
        with self._dev_lock:
            state = self.backend.read()
        t_sample = time.perf_counter()
        self._state = state
        self._check_robot(state, t)
        q_meas, tensions = self._measured_q(state)
        if self.fault is None and tensions.max() > cfg.safety.tension_limit_N:
            i, j = np.unravel_index(int(np.argmax(tensions)), tensions.shape)
            self._trip(
                t,
                f"tension limit: unit {i + 1} cable {j + 1} at {tensions[i, j]:.1f} N > "
                f"{cfg.safety.tension_limit_N:g} N",
            )
        est = self.estimator.update(q_meas, tensions, t)
        c = est.contact_unit
        self.contact_ticks[c] += 1
        if c:
            tb = est.torque_base
            mag = math.sqrt(float(tb @ tb))
            if mag > self.max_torque_Nm[c - 1]:
                self.max_torque_Nm[c - 1] = mag
        # render
        torque = render_torque(est)
        if self.refiner is not None and c:
            self.refiner.submit(t, q_meas, tensions, est)
            corrected = self.refiner.correct(t, c, torque)
            if corrected is not None:
                torque = corrected
                self.refined_ticks += 1
        units = [UnitTorque(c, torque, True)] if c else []
        self._render_state, cmd = render_step(cfg.render, self._render_state, units, t)
        if self.fault is not None or cfg.feedback in ("torque", "none"):
            cmd = ALL_OFF
        sent = self._send_glove(cmd, t)
        if sent:
            self.stats.latency.add(time.perf_counter() - t_sample)
        for ch, a in enumerate(cmd.amplitude):
            if a > 0:
                self.glove_on_ticks[ch] += 1
        if cfg.feedback in ("torque", "both") and self.fault is None and c:
            fb = torque_feedback(
                torque, cfg.torque_feedback_gain, cfg.master_max_torque_Nm
            ).torque_Nm
            if not np.array_equal(fb, self._last_feedback):
                self._feedback(fb, t)
        elif self._last_feedback.any():  # back to zero once
            self._feedback(np.zeros(3), t)
        # record
        rec = self.recorder
        if rec is not None:
            rec.motor_state(state)
            rec.tensions(t, tensions)
            rec.estimate(
                t, estimate_payload(est, torque if self.refiner is not None and c else None)
            )
        k = self._tick
        if k % cfg.history_every == 0:
            h = (k // cfg.history_every) % cfg.history_len
            self._hist_t[h] = t
            self._hist_dM[h] = est.dM
            self._hist_k = k // cfg.history_every + 1
        self._tick += 1
        # the view reads a snapshot at tens of Hz: keep the parts, build it on demand
        # (one assignment: a reader in another thread sees one tick's parts)
        self._snap_parts = (
            self.clock(),
            self._tick,
            self.q_target,
            q_meas,
            state,
            est,
            inp,
            self._glove_cmd,
            self._last_feedback,
            self.fault,
            tensions,
        )

    def _measured_q(self, state: MotorState) -> tuple[FloatArray, FloatArray]:
        """(q (N, 2), tensions (N, 3)) from a motor sample: T = η·G·τ/ρ, and q from the
        motor angles less the stretch of the unwound cables under T (kinematics.driving)."""
        T = state.torque_Nm * self._t_from_tau
        theta = state.position_rad * (1.0 + self._e * T)
        uv = (self._A_theta @ theta.ravel() - self._A_T @ T.ravel()).reshape(self._n, 2)
        return _q_of(uv), T

    def _check_robot(self, state: MotorState, t: float) -> None:
        if state.fault and self.fault is None:
            self._trip(t, f"robot fault: {state.fault}")
        if self._robot_t_last is None or state.t_s != self._robot_t_last:
            self._robot_t_last = state.t_s
            self._robot_t_changed = t
        elif (
            self.config.realtime
            and self.fault is None
            and t - self._robot_t_changed > self.config.safety.watchdog_s
        ):
            self._trip(t, f"robot feedback stalled for {(t - self._robot_t_changed) * 1e3:.0f} ms")

    # -- targets -----------------------------------------------------------------------------
    def _update_target(self, inp: MasterInput, t: float) -> None:
        n, scale = self._n, self.config.safety.motion_scale
        key = (inp.mode, inp.selected_unit, inp.clutch)
        self._target_done = inp.mode == "joint"  # task mode: IK iterates on every call
        if inp.selected_unit >= n:
            return
        if not inp.clutch:
            self._anchor = None
            self._anchor_key = key
            return
        if self._anchor is None or key != self._anchor_key:
            self._target_done = False  # the next tick applies the motion from the anchor
            # (re-)engage: motion from here on is relative to this master pose
            self._anchor_key = key
            if inp.mode == "joint":
                assert inp.joint_target is not None
                self._anchor = (_uv(inp.joint_target), _uv_of(self.q_target)[inp.selected_unit])
            else:
                assert inp.tip_target_m is not None
                tip = forward(self.robot, self.q_target)[-1, :3, 3]
                self._anchor = (np.array(inp.tip_target_m), tip)
            return
        if inp.mode == "joint":
            assert inp.joint_target is not None
            m0, r0 = self._anchor
            uv = r0 + scale * (_uv(inp.joint_target) - m0)
            uv_all = _uv_of(self.q_target)
            uv_all[inp.selected_unit] = uv
            self.q_target = _q_of(self._limit_uv(uv_all))
        else:
            assert inp.tip_target_m is not None
            if t - self._ik_t < self.config.ik_period_s:
                return
            self._ik_t = t
            m0, p0 = self._anchor
            goal = p0 + scale * (np.asarray(inp.tip_target_m) - m0)
            res = inverse(self.robot, goal, q0=self.q_target, max_iter=15, restarts=0)
            q = np.asarray(res.q)
            if np.all(np.isfinite(q)):
                self.q_target = q_from_uv(self._limit_uv(uv_from_q(q)))

    def _limit_uv(self, uv: FloatArray) -> FloatArray:
        beta = np.hypot(uv[:, 0], uv[:, 1])
        s = np.minimum(1.0, self._beta_lim / np.maximum(beta, 1e-300))
        return uv * s[:, None]

    def _rate_limit(self) -> None:
        step = self.config.safety.max_joint_speed_rad_s * self._dt
        cur = _uv_of(self._q_cmd)
        d = _uv_of(self.q_target) - cur
        norm = float(np.max(np.hypot(d[:, 0], d[:, 1])))
        if norm > step:
            d *= step / norm
        else:  # reached: nothing to do until the target changes (a new q_target array)
            self._cmd_reached = self.q_target
        if norm > 0:
            self._q_cmd = _q_of(self._limit_uv(cur + d))

    def _send_setpoint(self, t: float) -> None:
        q = self._q_cmd
        # q_cmd is replaced, never changed in place: the same object has the same θ
        if q is self._setpoint_q_obj or (
            self._setpoint_q is not None and np.array_equal(q, self._setpoint_q)
        ):
            assert self._setpoint_theta is not None
            theta = self._setpoint_theta
            finite = self._setpoint_finite
        else:
            # cable-stretch compensation: the free-space tensions at q stretch the cables
            sp = self._setpoint_map
            theta = motor_angles(self.robot, q, self._model.tensions(q)) if sp is None else sp(q)
            # a sum is non-finite if any element is (or on overflow: refused, safe side)
            finite = math.isfinite(float(theta.sum()))
            self._setpoint_q, self._setpoint_theta = q.copy(), theta
            self._setpoint_finite = finite
            if self.recorder is not None and finite:
                self.recorder.setpoint(t, theta, q)
        self._setpoint_q_obj = q
        if not finite:
            self._trip(t, "set-point: non-finite motor angle (not sent)")
            return
        off = self._sp_offset
        if off is not None:  # after a reset: fade the held angles' remainder out
            theta = theta + off
            step = RESET_OFFSET_RATE_RAD_S * self._dt
            off = off - np.clip(off, -step, step)
            self._sp_offset = off if np.any(off) else None
        with self._dev_lock:
            self.backend.command(theta)

    # -- outputs -----------------------------------------------------------------------------
    def _send_glove(self, cmd: GloveCommand, t: float) -> bool:
        if self.glove is None:
            return False
        if cmd == self._glove_cmd and t - self._glove_sent_t < self.config.glove_keepalive_s:
            return False
        try:
            with self._dev_lock:
                ok = self.glove.send(cmd)
        except Exception as exc:
            ok = False
            err = f"{type(exc).__name__}: {exc}"
        else:
            err = "link down"
        if ok:
            self._glove_cmd, self._glove_sent_t = cmd, t
            self._glove_down_since = None
            if self.recorder is not None:
                self.recorder.glove_command(t, cmd)
            return True
        if self._glove_down_since is None:
            self._glove_down_since = t
        down = t - self._glove_down_since
        if self.fault is None and (err != "link down" or down >= self.config.safety.watchdog_s):
            self._trip(t, f"glove lost: {err}" + (f" for {down * 1e3:.0f} ms" if down else ""))
        return False

    def _feedback(self, torque: FloatArray, t: float) -> None:
        self._last_feedback = torque
        try:
            self.master.render_wrench(np.zeros(3), torque)
        except Exception:
            return
        if self.recorder is not None:
            self.recorder.master_feedback(t, np.zeros(3), torque)

    def _safe_outputs(self) -> None:
        """Glove all-off, robot held, master feedback zero (best effort, any thread)."""
        got = self._dev_lock.acquire(timeout=0.002)
        try:
            if self.glove is not None:
                try:
                    self.glove.send(ALL_OFF)
                    self._glove_cmd = ALL_OFF
                except Exception:
                    pass
            with contextlib.suppress(Exception):
                self.backend.hold(self.fault)
        finally:
            if got:
                self._dev_lock.release()
        with contextlib.suppress(Exception):
            self.master.render_wrench(np.zeros(3), np.zeros(3))
        self._last_feedback = np.zeros(3)

    def _trip(self, t: float, reason: str) -> None:
        if self.fault is not None:
            return
        self.fault = reason
        self.trips.append((t, reason))
        self._safe_outputs()
        self.trip_wall_s = time.monotonic()

    def _do_reset(self, t: float) -> None:
        self._estop_request = None
        if self.fault is None:
            return
        self.fault = None
        self._glove_down_since = None
        self._robot_t_changed = t
        self._render_state = RenderState()
        with self._dev_lock:
            self.backend.enable()
            state = self.backend.read()
        # Hold where the robot is: the motors keep their present angles θ. The command
        # that resumes from there is the q whose set-point is θ (not the measured q: in
        # contact the robot is deflected, and θ_sp(q_measured) lies tens of mrad away, a
        # step the drive's position loop answers with a saturated torque, i.e. a ~90 N
        # pull). What θ_sp cannot reach (each unit's common mode) becomes a set-point
        # offset that fades at a rate the drive follows without a transient.
        theta = state.position_rad
        if not np.all(np.isfinite(theta)):
            self._trip(t, "reset: non-finite motor angles (robot still held)")
            return
        q_meas, _ = self._measured_q(state)
        q = self._command_for(theta, q_meas)
        self.q_target, self._q_cmd = q.copy(), q.copy()
        self._anchor = None
        self._target_done = False
        th_q = self._theta_for(q)
        self._setpoint_q, self._setpoint_theta = q.copy(), th_q
        self._setpoint_finite = bool(np.all(np.isfinite(th_q)))
        self._setpoint_q_obj = None
        self._sp_offset = theta - th_q if self._setpoint_finite else None

    def _theta_for(self, q: FloatArray) -> FloatArray:
        """The set-point θ (N, 3) for the command q (N, 2)."""
        sp = self._setpoint_map
        return motor_angles(self.robot, q, self._model.tensions(q)) if sp is None else sp(q)

    def _command_for(self, theta: FloatArray, q0: FloatArray) -> FloatArray:
        """The command q (N, 2) whose set-point is closest to θ (N, 3) in least squares
        (Gauss–Newton in (u, v) from q0; θ_sp is nearly linear there, so a few steps)."""
        uv = _uv_of(q0).ravel()
        n2 = uv.size
        eps = 1e-6
        for _ in range(8):
            th = self._theta_for(_q_of(uv.reshape(-1, 2))).ravel()
            r = theta.ravel() - th
            J = np.empty((th.size, n2))
            for k in range(n2):
                d = uv.copy()
                d[k] += eps
                J[:, k] = (self._theta_for(_q_of(d.reshape(-1, 2))).ravel() - th) / eps
            step, *_ = np.linalg.lstsq(J, r, rcond=None)
            if not np.all(np.isfinite(step)):
                break
            uv = uv + step
            if float(np.max(np.abs(step))) < 1e-12:
                break
        q = _q_of(self._limit_uv(uv.reshape(-1, 2)))
        return q if np.all(np.isfinite(q)) else q0.copy()

    def _snapshot(
        self,
        state: MotorState,
        q_meas: FloatArray,
        est: ContactEstimate,
        inp: MasterInput | None,
        tensions: FloatArray | None = None,
    ) -> Snapshot:
        return Snapshot(
            t_s=self.clock(),
            tick=self._tick,
            q_target=self.q_target.copy(),
            q_measured=q_meas,
            motor_rad=state.position_rad,
            torque_Nm=state.torque_Nm,
            tensions_N=state.torque_Nm * self._t_from_tau if tensions is None else tensions,
            estimate=est,
            glove=self._glove_cmd,
            feedback_torque_Nm=self._last_feedback,
            fault=self.fault,
            held=state.held,
            master=inp,
        )


def _pin_to_cpu0() -> set[int] | None:
    """Keep the calling thread (Linux: only it) on CPU 0, where the plant and recorder
    workers never run; returns the previous set, or None where not possible."""
    try:
        old = os.sched_getaffinity(0)
        if len(old) > 1 and 0 in old:
            os.sched_setaffinity(0, {0})
            return old
    except (AttributeError, OSError):
        pass
    return None


def _unpin(cpus: set[int] | None) -> None:
    if cpus is not None:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, cpus)


def _uv_of(q: FloatArray) -> FloatArray:
    """uv_from_q for one (N, 2) array, without the general function's stacking."""
    out = np.empty_like(q)
    np.multiply(q[:, 1], np.cos(q[:, 0]), out=out[:, 0])
    np.multiply(q[:, 1], np.sin(q[:, 0]), out=out[:, 1])
    return out


def _q_of(uv: FloatArray) -> FloatArray:
    """q_from_uv for one (N, 2) array (same values: α = 0 where β = 0)."""
    out = np.empty_like(uv)
    np.hypot(uv[:, 0], uv[:, 1], out=out[:, 1])
    np.arctan2(uv[:, 1], uv[:, 0], out=out[:, 0])
    out[out[:, 1] <= 0.0, 0] = 0.0
    return out


def _uv(joint: tuple[float, float]) -> FloatArray:
    a, b = joint
    return np.array([b * math.cos(a), b * math.sin(a)])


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


def _motor_names() -> tuple[str, ...]:
    from cathsense.render import MOTOR_NAMES

    return MOTOR_NAMES


__all__ = ["FEEDBACK_MODES", "LoopConfig", "LoopStats", "Runtime", "SafetyConfig", "Snapshot"]
