"""Trials with a person at the master, through the teleoperation runtime (issue 7).

Each trial builds the simulated system of :func:`cathsense.runtime.system.build_sim_system`
for the trial's scene (the study scene placed as a runtime scene, :func:`runtime_scene`),
the chosen master (``web``: the browser view's controls; ``script``: a scripted operator
for dry runs and tests; or a hardware master) and the condition's feedback — *vibrotactile*:
the sim glove on, no torque on the master; *torque*: −k·N on the master, the glove off.
The runtime records every signal (master input, set-points, motor state, tensions,
estimates, glove commands, master feedback, loop timing) into the trial's MCAP log; this
module adds ``/truth`` (the plant's contacts, their moment about o_(i−1), the tip) at every
new plant answer and ``/trial/event`` (start, end, timeout).

The trial: the experimenter is asked to start it (terminal); the loop runs until the
subject presses "end" — the button in the browser view, Enter in the terminal, or
:meth:`EndSignal.press` from code — or ``trial_timeout_s`` passes. Recorded: completion
time (loop time from the start to "end"), the maximum contact torque (truth: the plant's
contact loads about o_(c−1); estimate: the runtime's estimated torque), whether the robot
was truly free at "end" (no contact in the plant's latest answer), the tip path length and
the MCAP log. A safety trip (e-stop, watchdog, …) aborts the trial: no record is written,
the log is kept (set aside as ``*.aborted-N`` when the trial is run again).

In the browser the subject sees the robot and the tissue and the controls, not the
feedback (no torque arrow, glove panel or ΔM plot: ``LiveView(show_feedback=False)``),
so the condition's channel is the only feedback.
"""

from __future__ import annotations

import json
import math
import os
import select
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.kinematics import forward
from cathsense.robot import Robot
from cathsense.study.definition import StudyDefinition
from cathsense.study.plant import runtime_scene
from cathsense.study.runner import ChecklistRefusedError, Experimenter, TrialContext
from cathsense.study.store import fsync_path, set_aside
from cathsense.study.trial import render_settings, truth_payload
from cathsense.util.types import FloatArray

#: masters whose ``render_wrench`` cannot reach the hand (known without importing drivers)
NO_TORQUE_MASTERS = ("web", "script", "gamepad", "spacemouse")


class TrialAbortedError(CathsenseError, RuntimeError):
    """A safety trip ended the trial; nothing was recorded (the log is kept)."""


def loop_config(study: StudyDefinition, condition: str, rate_Hz: float, watchdog_s: float) -> Any:
    """The runtime's settings for ``condition``: the study's rendering, gain, torque limit
    and estimator noise; ``feedback`` selects glove (vibrotactile) or master (torque)."""
    from cathsense.runtime.loop import LoopConfig, SafetyConfig

    if condition not in ("vibrotactile", "torque"):
        raise ValueError(f"condition: expected vibrotactile or torque, got {condition!r}")
    fb = study.feedback
    return LoopConfig(
        rate_Hz=rate_Hz,
        feedback=condition,  # type: ignore[arg-type]
        torque_feedback_gain=fb.torque_gain,
        master_max_torque_Nm=fb.master_max_torque_Nmm * 1e-3,
        tension_noise_N=study.tension_noise_N,
        render=render_settings(study),
        safety=SafetyConfig(watchdog_s=watchdog_s),
    )


def master_renders_torque(master: str) -> bool | None:
    """Whether the master backend can push the hand (None: unknown, driver not loadable)."""
    if master in NO_TORQUE_MASTERS:
        return False
    try:
        from cathsense.devices.master import backend_class

        return bool(backend_class(master).supports_feedback)
    except Exception:
        return None


class EndSignal:
    """The subject's "end": pressed once, from any thread; remembers who pressed it."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.source: str | None = None

    def press(self, source: str) -> None:
        if not self._event.is_set():
            self.source = source
            self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()


class TerminalEndKey:
    """Presses ``end`` when a line (Enter) arrives on stdin; stops cleanly (select with a
    timeout, so no thread is left blocked in ``readline``). End of input is ignored."""

    def __init__(self, end: EndSignal, stream: Any = None) -> None:
        self.end = end
        self.stream = stream if stream is not None else sys.stdin
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="study-end-key", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            fd = self.stream.fileno()
        except (AttributeError, OSError, ValueError):
            return  # not a real stream (captured by a test runner): nothing to watch
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
            except (OSError, ValueError):
                return
            if ready:
                line = os.read(fd, 4096)
                if not line:
                    return  # end of input: not a key press
                if b"\n" in line:
                    self.end.press("terminal")
                    return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


@dataclass
class TrialMonitor:
    """Ground truth and timing of one running trial, sampled before every loop tick.

    t_s: trial time (loop clock since the start); the truth is taken from each new plant
    answer (``backend.plant.view()``), every one also written to ``/truth``.
    """

    system: Any
    end: EndSignal
    t0: float
    t_s: float = 0.0
    max_truth_Nm: float = 0.0
    initial_truth_Nm: float | None = None
    in_contact: bool = True
    path_m: float = 0.0
    q: FloatArray | None = None
    answers: int = 0
    ticks: int = 0
    feedback_ticks: int = 0  # ticks on which the condition's channel was on
    ended_at: float | None = None
    _last_view: Any = None
    _tip: FloatArray | None = None

    def sample(self) -> None:
        sys_ = self.system
        self.t_s = sys_.runtime.clock() - self.t0
        snap = sys_.runtime.snapshot()
        self.ticks += 1
        if any(a > 0 for a in snap.glove.amplitude) or np.any(snap.feedback_torque_Nm):
            self.feedback_ticks += 1
        view = sys_.backend.plant.view()
        if view is None or view is self._last_view:
            return
        self._last_view = view
        self.answers += 1
        robot = sys_.robot
        frames = forward(robot, view.q)
        tq = np.zeros((robot.n_units, 3))
        for p, f, u in zip(
            view.contact_points_m, view.contact_forces_N, view.contact_units, strict=True
        ):
            tq[int(u) - 1] += np.cross(p - frames[int(u) - 1, :3, 3], f)
        msg = truth_payload(
            robot, view.q, view.contact_points_m, view.contact_forces_N, view.contact_units, tq
        )
        mag = float(msg["max_torque_Nm"])
        if self.initial_truth_Nm is None:
            self.initial_truth_Nm = mag
        self.max_truth_Nm = max(self.max_truth_Nm, mag)
        self.in_contact = bool(msg["in_contact"])
        tip = np.asarray(msg["tip_m"])
        if self._tip is not None:
            self.path_m += float(np.linalg.norm(tip - self._tip))
        self._tip = tip
        self.q = np.asarray(view.q)
        if sys_.recorder is not None:
            sys_.recorder.write("/truth", sys_.runtime.clock(), msg)


@dataclass
class RuntimeTrials:
    """A :class:`cathsense.study.runner.TrialRunner` for a person at the master.

    master: ``web`` (browser controls), ``script`` (with ``script``: a scripted operator;
    "end" is pressed when the script has finished), or a hardware backend name;
    plant: the sim plant (``quasistatic`` or ``cosserat``); rate_Hz: loop rate;
    realtime: wall clock (False: virtual clock, for dry runs and tests); view: serve the
    browser view (``host``, ``port``); terminal_end: Enter on stdin presses "end";
    experimenter: asked to start each trial (``wait(message)`` if it has one);
    on_tick: called with the :class:`TrialMonitor` before every tick (e.g. a test that
    presses ``monitor.end``); watchdog_s: the runtime's stall limit.
    """

    master: str = "web"
    script: str | Path | None = None
    plant: str = "quasistatic"
    rate_Hz: float = 1000.0
    realtime: bool = True
    view: bool = True
    host: str = "127.0.0.1"
    port: int = 8080
    terminal_end: bool = True
    experimenter: Experimenter | None = None
    on_tick: Callable[[TrialMonitor], None] | None = None
    watchdog_s: float = 0.05
    flush_period_s: float = 0.5
    view_url: str | None = None

    def __post_init__(self) -> None:
        if self.master == "script" and self.script is None:
            raise ValueError("script: the script master needs a script file")
        if not (math.isfinite(self.rate_Hz) and self.rate_Hz > 0):
            raise ValueError(f"rate_Hz: must be > 0, got {self.rate_Hz!r}")

    def describe(self) -> dict[str, Any]:
        return {
            "model": "person at the master (runtime)",
            "master": self.master,
            "script": None if self.script is None else str(self.script),
            "plant": self.plant,
            "rate_Hz": self.rate_Hz,
            "realtime": self.realtime,
            "view": self.view,
        }

    def stage_checks(
        self, study: StudyDefinition, condition: str, experimenter: Experimenter
    ) -> dict[str, Any]:
        """Torque condition: the master must push the hand, or the experimenter confirms
        going on without (recorded as ``torque_on_hand: false``)."""
        if condition != "torque":
            return {"master": self.master}
        renders = master_renders_torque(self.master)
        if renders:
            return {"master": self.master, "torque_on_hand": True}
        what = "cannot" if renders is False else "may not"
        if not experimenter.confirm(
            f"The {self.master!r} master {what} render torque on the hand, so the torque "
            "condition gives no haptic feedback; continue anyway (recorded)?"
        ):
            raise ChecklistRefusedError(
                f"torque condition: the {self.master!r} master does not render torque; "
                "use a torque-feedback master (e.g. touch) or confirm to continue without"
            )
        return {"master": self.master, "torque_on_hand": renders}

    def _wait(self, message: str) -> None:
        exp = self.experimenter
        if exp is None:
            return
        wait = getattr(exp, "wait", None)
        if wait is not None:
            wait(message)
        else:
            exp.info(message)

    def run(self, study: StudyDefinition, robot: Robot, ctx: TrialContext) -> dict[str, Any]:
        from cathsense.runtime.system import build_sim_system

        scene = ctx.planned.scene
        rscene = runtime_scene(scene, robot)
        cfg = loop_config(study, ctx.condition, self.rate_Hz, self.watchdog_s)
        label = "training" if ctx.planned.training else scene.name
        banner = (
            f"**Trial {ctx.planned.index + 1} of {ctx.n_trials}** ({label}), condition "
            f"**{ctx.condition}**. Back the robot off the tissue; press **End** when you "
            "feel no more feedback."
        )
        self._wait(
            f"{ctx.subject} stage {ctx.stage} ({ctx.condition}), trial "
            f"{ctx.planned.index + 1}/{ctx.n_trials} ({label}): press Enter to start"
        )
        path = ctx.log_path
        set_aside(path)
        system = build_sim_system(
            robot=robot,
            scene=rscene,
            plant=self.plant,
            master=self.master,
            script=self.script,
            config=cfg,
            realtime=self.realtime,
            record=path,
            seed=ctx.seed % 2**32,
        )
        view = key = None
        try:
            rec = system.recorder
            rec.flush_period_s = self.flush_period_s
            trial = {
                **ctx.settings(study),
                "operator": self.describe(),
                "study_scene": asdict(scene),
                "trial_timeout_s": study.trial_timeout_s,
            }
            rec.attach("trial.json", json.dumps(trial, indent=1).encode())
            end = EndSignal()
            rt = system.runtime
            monitor = TrialMonitor(system, end, rt.clock())
            monitor.sample()
            if not monitor.in_contact:
                raise ValueError(
                    f"scene {scene.name!r}: the robot starts out of contact in the runtime's "
                    f"{self.plant} plant (increase depth_mm)"
                )
            if self.view:
                from cathsense.ui.view import LiveView

                view = LiveView(
                    system,
                    host=self.host,
                    port=self.port,
                    show_feedback=False,
                    banner=banner,
                    on_end=lambda: end.press("browser"),
                )
                if view.url != self.view_url and self.experimenter is not None:
                    self.experimenter.info(f"browser view for the subject: {view.url}")
                self.view_url = view.url
            if self.terminal_end:
                key = TerminalEndKey(end)
            script_master = self.master == "script"
            # the trial's clock starts with the loop's first tick (not before the view was up,
            # nor while a cold start delays the loop's first slot)
            started = False

            def until() -> bool:
                nonlocal started
                if not started:
                    started = True
                    monitor.t0 = rt.clock()
                    rec.write("/trial/event", monitor.t0, {"event": "start", "trial": trial})
                monitor.sample()
                if script_master and getattr(system.master, "finished", False):
                    end.press("script")
                if self.on_tick is not None:
                    self.on_tick(monitor)
                if end.is_set() and monitor.ended_at is None:
                    monitor.ended_at = monitor.t_s
                return end.is_set() or rt.fault is not None

            wall0 = time.monotonic()
            rt.run_for(study.trial_timeout_s, until=until)
            wall = time.monotonic() - wall0
            monitor.sample()
            fault = rt.fault
            ended_by = "end" if monitor.ended_at is not None else "timeout"
            t_end = monitor.ended_at if monitor.ended_at is not None else monitor.t_s
            rec.write(
                "/trial/event",
                rt.clock(),
                {
                    "event": "fault" if fault else ended_by,
                    "source": end.source,
                    "fault": fault,
                    "free_at_end": not monitor.in_contact,
                },
            )
            summary = rt.summary()
        finally:
            if key is not None:
                key.close()
            if view is not None:
                view.close()
            system.close()  # stops the loop, holds, glove off, closes the MCAP log
            fsync_path(path)
        if fault is not None:
            raise TrialAbortedError(
                f"{ctx.subject} stage {ctx.stage} trial {ctx.planned.index}: aborted by "
                f"{fault}; nothing recorded (log kept: {path.name})"
            )
        loop = summary["loop"]
        q_final = monitor.q if monitor.q is not None else rscene.start_q
        return {
            "ended_by": ended_by,
            "end_source": end.source,
            "completion_time_s": round(float(t_end), 6),
            "free_at_end": not monitor.in_contact,
            "max_torque_truth_Nmm": monitor.max_truth_Nm * 1e3,
            "max_torque_est_Nmm": float(np.max(rt.max_torque_Nm)) * 1e3,
            "initial_torque_truth_Nmm": (monitor.initial_truth_Nm or 0.0) * 1e3,
            "path_length_mm": monitor.path_m * 1e3,
            "final_q_deg": np.degrees(q_final).round(4).tolist(),
            "steps": int(loop["ticks"]),
            "operator": "master",
            "master": self.master,
            "plant": self.plant,
            "realtime": self.realtime,
            "wall_s": round(wall, 3),
            "loop_late_fraction": loop["late_fraction"],
            "plant_answers": monitor.answers,
            "feedback_on_fraction": monitor.feedback_ticks / max(monitor.ticks, 1),
        }
