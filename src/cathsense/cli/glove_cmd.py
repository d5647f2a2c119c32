"""``cathsense glove``: render a torque as motor commands; pulse-test a glove device."""

from __future__ import annotations

from typing import Any

import click

from cathsense.cli.common import CLIError, emit_json, parse_matrix

PROFILE_CHOICE = click.Choice(["ERM", "LRA", "voice-coil"], case_sensitive=False)


@click.group()
def glove() -> None:
    """Vibrotactile glove: render torques to the six motors, test a device."""


@glove.command("render")
@click.option("--torque-nmm", "torque", required=True, help='Torque in frame {0}, N·mm: "x,y,z".')
@click.option("--profile", default=None, type=PROFILE_CHOICE, help="Actuator profile.")
@click.option(
    "--calibration",
    "calibration_path",
    default=None,
    type=click.Path(dir_okay=False),
    help="Per-subject calibration profile (TOML).",
)
def render_cmd(torque: str, profile: str | None, calibration_path: str | None) -> None:
    """Print the six motor commands for one torque (steady state) as JSON."""
    from cathsense.render import RenderSettings, get_profile, render_torque
    from cathsense.render.calibration_file import load_calibration

    m = parse_matrix(torque, "--torque-nmm", cols=3)
    if m.shape[0] != 1:
        raise CLIError(f"--torque-nmm: give one torque x,y,z (got {m.shape[0]} rows)")
    if calibration_path is not None:
        settings = load_calibration(calibration_path).settings(profile)
    else:
        settings = RenderSettings(profile=get_profile(profile or "voice-coil"))
    emit_json(render_torque(m[0] * 1e-3, settings).to_json())


@glove.command("test")
@click.option("--port", default=None, help="Serial port of the glove (e.g. /dev/ttyACM0).")
@click.option("--sim", is_flag=True, help="Use the in-process simulated glove.")
@click.option(
    "--emulator", is_flag=True, help="Start a device emulator on a pseudo-terminal and use it."
)
@click.option("--baudrate", default=1_000_000, show_default=True, type=int)
@click.option("--profile", default="voice-coil", type=PROFILE_CHOICE, show_default=True)
@click.option("--pulse-ms", default=200.0, show_default=True, type=float)
@click.option("--gap-ms", default=100.0, show_default=True, type=float)
def test_cmd(
    port: str | None,
    sim: bool,
    emulator: bool,
    baudrate: int,
    profile: str,
    pulse_ms: float,
    gap_ms: float,
) -> None:
    """Pulse each motor in turn and report what the device applied, as JSON.

    A motor is ok only when its command was acknowledged (not REJECTED), every reply
    during the pulse showed it at the commanded level and the others off, no fault,
    reconnect or watchdog trip interrupted it, and it was off afterwards.
    """
    from cathsense.devices.glove import GloveError, open_glove
    from cathsense.devices.glove.pulse_test import run_pulse_test
    from cathsense.render import calibration_sequence, get_profile

    if sum((port is not None, sim, emulator)) != 1:
        raise CLIError("give exactly one of --port PORT, --sim or --emulator")
    try:
        pulses = calibration_sequence(get_profile(profile), pulse_ms * 1e-3, gap_ms * 1e-3)
    except ValueError as exc:
        raise CLIError(f"--pulse-ms/--gap-ms: {exc}") from None
    emu: Any = None
    try:
        if emulator:
            from cathsense.devices.glove.emulator import GloveEmulator
            from cathsense.devices.glove.protocol import actuator_for_profile

            emu = GloveEmulator(actuator=actuator_for_profile(profile)).start()
            port = emu.port
        device = (
            open_glove("sim")
            if sim
            else open_glove("serial", port=port, baudrate=baudrate, actuator=profile)
        )
    except GloveError as exc:
        if emu is not None:
            emu.stop()
        msg = f"{exc} (--profile {profile})" if "actuator" in str(exc) else str(exc)
        raise CLIError(msg) from None
    try:
        with device:
            report = run_pulse_test(device, pulses, gap_ms * 1e-3)
            info = device.info()
            last = device.telemetry()
    except GloveError as exc:
        raise CLIError(str(exc)) from None
    finally:
        if emu is not None:
            emu.stop()
    ok = bool(report) and all(r["ok"] for r in report)
    stats = info.get("stats", {})
    emit_json(
        {
            "device": info,
            "crc_errors_at_device": None if last is None else last.crc_errors,
            "host_rx_errors": stats.get("rx_errors"),
            "motors": report,
            "ok": ok,
        }
    )
    if not ok:
        bad = ", ".join(r["name"] for r in report if not r["ok"])
        raise CLIError(f"glove test failed: not applied as commanded: {bad}")
