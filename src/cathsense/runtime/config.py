"""The loop's settings and what it publishes: LoopConfig, the estimator it builds, Snapshot."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from cathsense.devices.master.base import MasterInput
from cathsense.estimation import ContactEstimate, ContactEstimator, EstimatorConfig
from cathsense.estimation.drive import DriveParams
from cathsense.render import GloveCommand, RenderSettings
from cathsense.robot import Robot
from cathsense.runtime.safety import SafetyConfig, positive
from cathsense.runtime.sensing import JointReader
from cathsense.util.types import FloatArray

Feedback = Literal["vibrotactile", "torque", "both", "none"]
FEEDBACK_MODES: tuple[str, ...] = ("vibrotactile", "torque", "both", "none")


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the loop (see the module docstring).

    rate_Hz: tick rate of estimator and renderer; realtime: wall clock (else virtual);
    late_threshold_s: a tick starting later than this after its slot is late;
    feedback: which condition renders the estimate (glove, master torque, both, none);
    torque_feedback_gain, master_max_torque_Nm: the torque condition's −k·N and limit;
    glove_keepalive_s: resend an unchanged glove command this often;
    tension_noise_N: the estimator's noise model; solve_point: the point-force hypothesis
    for c ≥ 2 every tick (the torque about o_(c−1) the glove renders); drive_model: read
    the tensions through the motors' dynamics (cathsense.estimation.drive), with the
    calibration's drive where the calibration file has one; ik_period_s: task-mode IK rate;
    spin_s: busy-wait this long before a slot (a sleep ends late: with the loop thread's
    1 µs timer slack ~20 µs median, ~70 µs p99 on a busy machine);
    history_every: ticks per sample of the ΔM history the view plots;
    pretension_N: the slackest cable's tension in the set-points (at least the robot's
    min_tension): an elastic plant needs a margin so model error never slackens a cable
    (the demo's Cosserat plant uses 5 N);
    pin_cpu0: in real time, keep the loop thread on CPU 0 (the plant and recorder
    workers stay off it); helps on a quiet machine, hurts when other work loads CPU 0;
    rt_priority: in real time, the loop thread's SCHED_FIFO priority (1–99) where the
    system permits it (Linux: root, CAP_SYS_NICE or an rtprio limit; else the normal
    scheduler, and the summary's ``loop.rt_priority`` says 0); 0 (the default) never asks
    for it. With two CPU-bound jobs beside the loop on 2 cores, 10 took the ticks within
    1 ms from 88 % to 99.9 %, but the rest of the machine then shares what the loop
    leaves: on by default, a headless Chromium showing the view beside such a load missed
    90-s waits (docs/runtime.md);
    onset_confirm_s: how long a unit's χ² must stay above the entry level before it is
    reported and held by the hysteresis (the estimator's ``debounce`` and
    ``onset_streak``, in ticks): the drive model's residual is correlated over a few ms
    in motion, and a motor stuck in its Coulomb band after a move reads a bias that can
    sit between the release and entry levels, so one sample above entry is no contact;
    6 ms keeps detection within 10 ms of a contact's onset.
    """

    rate_Hz: float = 1000.0
    realtime: bool = True
    late_threshold_s: float = 1e-3
    feedback: Feedback = "vibrotactile"
    torque_feedback_gain: float = 1.0
    master_max_torque_Nm: float = 0.3
    glove_keepalive_s: float = 0.02
    tension_noise_N: float = 0.08
    solve_point: bool = True
    drive_model: bool = True
    ik_period_s: float = 0.01
    spin_s: float = 1.5e-4
    history_every: int = 10
    history_len: int = 1000
    pretension_N: float = 0.0
    calibration_path: str | None = None
    pin_cpu0: bool = False
    rt_priority: int = 0
    onset_confirm_s: float = 0.006
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    render: RenderSettings = field(
        default_factory=lambda: RenderSettings(
            calibration=_default_calibration(), saturation_Nmm=60.0
        )
    )

    def __post_init__(self) -> None:
        positive("rate_Hz", self.rate_Hz)
        positive("late_threshold_s", self.late_threshold_s)
        positive("glove_keepalive_s", self.glove_keepalive_s)
        positive("tension_noise_N", self.tension_noise_N)
        positive("ik_period_s", self.ik_period_s, zero_ok=True)
        positive("spin_s", self.spin_s, zero_ok=True)
        positive("torque_feedback_gain", self.torque_feedback_gain, zero_ok=True)
        positive("onset_confirm_s", self.onset_confirm_s)
        positive("master_max_torque_Nm", self.master_max_torque_Nm)
        if self.feedback not in FEEDBACK_MODES:
            raise ValueError(f"feedback: expected one of {FEEDBACK_MODES}, got {self.feedback!r}")
        if not isinstance(self.rt_priority, int) or not 0 <= self.rt_priority <= 99:
            raise ValueError(f"rt_priority: expected an integer 0–99, got {self.rt_priority!r}")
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


def make_estimator(robot: Robot, config: LoopConfig) -> ContactEstimator:
    """The loop's estimator: the model baseline, or a calibration file's baseline and
    friction compensation (``cathsense calibrate``) when ``config.calibration_path`` is set."""
    debounce = max(1, round(config.onset_confirm_s * config.rate_Hz))
    est_cfg = EstimatorConfig(
        tension_noise_N=config.tension_noise_N,
        solve_point=config.solve_point,
        debounce=debounce,
        onset_streak=debounce,
        handover_debounce=max(EstimatorConfig.handover_debounce, debounce),
    )
    # in real time a stale rod Jacobian is rebuilt in slices over the next ticks, so that
    # no tick holds up the loop, each slice after the tick's outputs are out (the loop's
    # "background" stage); on a virtual clock at once, in the tick
    bg = config.realtime
    if config.calibration_path is None:
        est = ContactEstimator(robot, est_cfg, baseline="model", rod_background=bg)
        est.defer_background = bg
        return est
    from cathsense.estimation.calibration import load_calibration

    cal = load_calibration(config.calibration_path)
    est = ContactEstimator(
        robot,
        est_cfg,
        baseline="calibrated",
        calibration=cal.baseline(robot),
        friction=cal.friction_compensation(),
        rod_background=bg,
    )
    est.defer_background = bg
    return est


def make_reader(robot: Robot, config: LoopConfig) -> JointReader:
    """The loop's reading of motor samples: through the drive model (the calibration's
    drive where the calibration file has one, else the description's), or not."""
    drive: DriveParams | bool | None = None
    if config.drive_model:
        drive = True
        if config.calibration_path is not None:
            from cathsense.estimation.calibration import load_calibration

            fitted = load_calibration(config.calibration_path).drive_params()
            drive = True if fitted is None else fitted
    return JointReader(robot, drive, config.tension_noise_N)


@dataclass(frozen=True)
class Snapshot:
    """The loop's latest state for the view (replaced, never mutated, every tick).

    q_target, q_measured: (N, 2); motor_rad, torque_Nm, tensions_N: (N, 3); estimate;
    rendered_torque_Nm: (3,) the torque the glove renders, frame {0}; glove: the command
    sent; feedback_torque_Nm: (3,) to the master; fault: the latched trip reason or None;
    fault_t_s: its loop time; held: robot holding; master: the last input.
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
    rendered_torque_Nm: FloatArray = field(default_factory=lambda: np.zeros(3))
    fault_t_s: float | None = None


__all__ = ["FEEDBACK_MODES", "Feedback", "LoopConfig", "Snapshot", "make_estimator", "make_reader"]
