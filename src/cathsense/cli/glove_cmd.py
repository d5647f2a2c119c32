"""``cathsense glove``: render a torque as motor commands; pulse-test a glove device."""

from __future__ import annotations

import time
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
    """Pulse each motor in turn and report the device's telemetry as JSON."""
    from cathsense.devices.glove import GloveError, open_glove
    from cathsense.render import MOTOR_NAMES, calibration_sequence, get_profile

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

            emu = GloveEmulator().start()
            port = emu.port
        device = open_glove("sim") if sim else open_glove("serial", port=port, baudrate=baudrate)
    except GloveError as exc:
        if emu is not None:
            emu.stop()
        raise CLIError(str(exc)) from None
    report: list[dict[str, Any]] = []
    try:
        with device:
            for p in pulses:
                device.send(p.command)
                tel = device.wait_ack(0.5)
                rtt = getattr(device, "rtt_s", None)
                time.sleep(p.duration_s)
                device.all_off()
                off = device.wait_ack(0.5)
                applied = tel.amplitudes[p.channel] / 255 if tel is not None else None
                report.append(
                    {
                        "name": MOTOR_NAMES[p.channel],
                        "commanded_amplitude": p.level,
                        "frequency_Hz": p.command.frequency_Hz[p.channel],
                        "acknowledged": tel is not None,
                        "applied_amplitude": applied,
                        "others_off": tel is not None
                        and all(a == 0 for c, a in enumerate(tel.amplitudes) if c != p.channel),
                        "off_after_pulse": off is not None and not any(off.amplitudes),
                        "rtt_ms": None if rtt is None or tel is None else round(rtt * 1e3, 3),
                    }
                )
                time.sleep(gap_ms * 1e-3)
            info = device.info()
            last = device.telemetry()
    except GloveError as exc:
        raise CLIError(str(exc)) from None
    finally:
        if emu is not None:
            emu.stop()
    ok = all(
        r["acknowledged"]
        and r["others_off"]
        and r["off_after_pulse"]
        and abs(r["applied_amplitude"] - r["commanded_amplitude"]) <= 0.5 / 255 + 1e-9
        for r in report
    )
    emit_json(
        {
            "device": info,
            "crc_errors_at_device": None if last is None else last.crc_errors,
            "motors": report,
            "ok": ok,
        }
    )
    if not ok:
        raise CLIError("glove test failed: some motor was not acknowledged as commanded")
