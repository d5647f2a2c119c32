"""``cathsense demo``: the simulated teleoperated system in the disengagement scene.

    cathsense demo                                   # browser view, web master, sim glove
    cathsense demo --headless --duration 5 --script run.csv   # CI: JSON summary, no browser

The view binds to 127.0.0.1 unless ``--host`` says otherwise. A recording goes to
``--log`` (default ``recordings/demo-<UTC time>.mcap`` under the current directory, a
git-ignored folder in the repository; ``--no-log`` for none); its path is printed at start.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import click

from cathsense.cli.common import CLIError, emit_json, robot_option
from cathsense.cli.signals import TERMINATED, Terminated, check_terminated, terminate_as_interrupt


def _plant_solves(system: Any) -> dict[str, Any] | None:
    """The simulated plant's answers and failed solves (a failed solve keeps the previous
    answer: a run with many of them was driven on stale tensions), or None."""
    plant = getattr(getattr(system, "backend", None), "plant", None)
    if plant is None:
        return None
    return {
        "answers": getattr(plant, "answers", None),
        "failures": int(getattr(plant, "failures", 0)),
        "last_error": getattr(plant, "last_error", None),
    }


def default_log_path(folder: str | Path = "recordings") -> str:
    """``recordings/demo-<UTC time>.mcap`` (the folder created; git-ignored in the repo)."""
    import datetime as dt

    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
    return str(d / f"demo-{stamp}.mcap")


@click.command()
@robot_option
@click.option(
    "--scene",
    default="disengage",
    show_default=True,
    help="Built-in scene (disengage, free, vessel) or a scene TOML file.",
)
@click.option(
    "--plant",
    type=click.Choice(["quasistatic", "cosserat", "kinematic"]),
    default="cosserat",
    show_default=True,
    help="Model behind the sim motors: the Cosserat rod (twists, as a real backbone does), "
    "the quasi-static constant-curvature model (no torsion), or kinematic (no load).",
)
@click.option(
    "--rate",
    "rate_hz",
    type=float,
    default=1000.0,
    show_default=True,
    help="Loop rate (estimator and renderer), Hz.",
)
@click.option(
    "--feedback",
    type=click.Choice(["vibrotactile", "torque", "both", "none"]),
    default="vibrotactile",
    show_default=True,
)
@click.option("--headless", is_flag=True, help="No browser view; print a JSON summary.")
@click.option(
    "--duration",
    type=float,
    default=None,
    help="Run this long (s); headless default: the script's length.",
)
@click.option(
    "--script",
    "script_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Master script (CSV); without it the web master is used.",
)
@click.option(
    "--virtual-time",
    is_flag=True,
    help="Headless only: run on a virtual clock, faster than real time.",
)
@click.option(
    "--log",
    "log_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="MCAP recording [default: recordings/demo-<UTC time>.mcap, created].",
)
@click.option("--no-log", is_flag=True, help="Do not record.")
@click.option("--host", default="127.0.0.1", show_default=True, help="View address.")
@click.option("--port", type=int, default=8080, show_default=True, help="View port.")
@click.option(
    "--watchdog-ms",
    type=float,
    default=150.0,
    show_default=True,
    help="Stall before glove off and robot hold (at 5 mm/s a catheter moves 0.75 mm in 150 ms).",
)
@click.option(
    "--rt-priority",
    type=click.IntRange(0, 99),
    default=0,
    show_default=True,
    help="The loop thread's SCHED_FIFO priority where the system permits it (root, "
    "CAP_SYS_NICE or an rtprio limit), e.g. 10 on a busy machine; 0: the normal "
    "scheduler. The summary's loop.rt_priority says what was in effect.",
)
@click.option(
    "--calibration",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="A `cathsense calibrate` file: calibrated baseline and friction compensation.",
)
def demo(
    robot_name: str,
    scene: str,
    plant: str,
    rate_hz: float,
    feedback: str,
    headless: bool,
    duration: float | None,
    script_path: str | None,
    virtual_time: bool,
    log_path: str | None,
    no_log: bool,
    host: str,
    port: int,
    watchdog_ms: float,
    rt_priority: int,
    calibration: str | None,
) -> None:
    """Run the simulated robot, master, glove and live view."""
    from cathsense.runtime.loop import LoopConfig, SafetyConfig
    from cathsense.runtime.scene import SceneFileError
    from cathsense.runtime.system import build_sim_system

    # every input is checked before anything starts (no worker, no file, no port)
    for option, value in (("--watchdog-ms", watchdog_ms), ("--rate", rate_hz)):
        if not (math.isfinite(value) and value > 0):
            raise CLIError(f"{option}: must be finite and > 0 (got {value:g})")
    if not no_log and log_path is not None:
        folder = Path(log_path).parent
        if not folder.is_dir():
            raise CLIError(f"--log: {log_path}: no such directory {str(folder)!r}")
        if not os.access(folder, os.W_OK):
            raise CLIError(f"--log: {log_path}: directory {str(folder)!r} is not writable")
    if virtual_time and not headless:
        raise CLIError("--virtual-time: only with --headless")
    if headless and script_path is None and duration is None:
        raise CLIError("--headless: give --script FILE or --duration S")
    if duration is not None and not duration > 0:
        raise CLIError(f"--duration: must be > 0 (got {duration})")
    if script_path is not None and not Path(script_path).is_file():
        raise CLIError(f"--script: {script_path}: no such file")
    try:
        cfg = LoopConfig(
            rate_Hz=rate_hz,
            feedback=feedback,  # type: ignore[arg-type]
            safety=SafetyConfig(watchdog_s=watchdog_ms * 1e-3),
            calibration_path=calibration,
            rt_priority=rt_priority,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    # from here on SIGTERM shuts down as Ctrl-C does (the workers also exit with us)
    with terminate_as_interrupt():
        record = None if no_log else (log_path or default_log_path())
        if record is not None:
            click.echo(f"recording to {record}", err=headless)
        try:
            system = build_sim_system(
                robot=robot_name,
                scene=scene,
                plant=plant,
                master="script" if script_path else "web",
                script=script_path,
                config=replace(cfg),
                realtime=not virtual_time,
                record=record,
            )
        except (SceneFileError, ValueError, OSError) as exc:
            raise CLIError(str(exc)) from None
        if TERMINATED.is_set():  # SIGTERM during the start: shut down before serving
            system.close()
            raise Terminated()
        _serve(system, plant, headless, duration, record, host, port)


def _report_trips(rt: Any, seen: int) -> int:
    """Print the trips since the ``seen`` first ones on the terminal; the new count."""
    trips = rt.trips
    for t, reason in trips[seen:]:
        click.echo(f"FAULT at t = {t:.3f} s: {reason}. Reset in the view resumes.", err=True)
    return len(trips)


def _serve(
    system: Any,
    plant: str,
    headless: bool,
    duration: float | None,
    record: str | None,
    host: str,
    port: int,
) -> None:
    """Run the demo until its end, Ctrl-C or SIGTERM; always shut down safely."""
    rt = system.runtime
    try:
        if headless:
            length = duration
            if length is None:
                length = float(getattr(system.master, "duration_s", 0.0)) + 0.5
            t0 = time.monotonic()
            # SIGTERM ends the run at a tick boundary; the finally below shuts down
            rt.run_for(length, until=TERMINATED.is_set)
            check_terminated()
            wall = time.monotonic() - t0
            out: dict[str, Any] = {
                "scene": system.scene.name,
                "plant": plant,
                "duration_s": length,
                "wall_s": wall,
                **rt.summary(),
                "log": record,
            }
            out["contacts_detected"] = [
                int(u) for u, n in out["contact_ticks_per_unit"].items() if n > 0
            ]
            out["plant_solves"] = _plant_solves(system)
            system.close()
            emit_json(out)
            return
        from cathsense.ui.view import LiveView

        view = LiveView(system, host=host, port=port)
        rt.start()
        click.echo(
            f"cathsense demo: open {view.url}  (scene {system.scene.name}, "
            f"plant {plant}; Ctrl-C to stop)"
        )
        try:
            end = None if duration is None else time.monotonic() + duration
            seen = 0
            while end is None or time.monotonic() < end:
                time.sleep(0.2)
                check_terminated()
                seen = _report_trips(rt, seen)
        except Terminated:
            raise
        except KeyboardInterrupt:
            pass
        finally:
            view.close()
    finally:
        system.close()
