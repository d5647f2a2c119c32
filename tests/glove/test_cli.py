"""`cathsense glove render` and `cathsense glove test`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cathsense.devices.glove.emulator import GloveEmulator
from cathsense.devices.glove.protocol import Actuator
from cathsense.render import MOTOR_NAMES, RenderSettings, get_profile, render_torque

EXPECTED_NAMES = [
    "palm_centre",
    "index_fingertip",
    "little_finger_root",
    "thumb_root",
    "middle_finger_root",
    "thenar_eminence",
]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "from cathsense.cli.main import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize("profile", ["ERM", "LRA", "voice-coil"])
def test_render_prints_six_named_motors(profile: str) -> None:
    r = _cli("glove", "render", "--torque-nmm", "30,-12,0.5", "--profile", profile)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [m["name"] for m in out["motors"]] == EXPECTED_NAMES == list(MOTOR_NAMES)
    ref = render_torque([0.030, -0.012, 0.0005], RenderSettings(profile=get_profile(profile)))
    assert [m["amplitude"] for m in out["motors"]] == list(ref.amplitude)
    assert [m["frequency_Hz"] for m in out["motors"]] == list(ref.frequency_Hz)
    on = [m["name"] for m in out["motors"] if m["amplitude"] > 0]
    assert on == ["palm_centre", "thumb_root"]


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (["--torque-nmm", "1,2"], "--torque-nmm"),
        (["--torque-nmm", "1,nan,2"], "non-finite"),
        (["--torque-nmm", "1,2,3", "--calibration", "/nonexistent.toml"], "nonexistent.toml"),
    ],
)
def test_render_bad_input_one_line_error(args: list[str], msg: str) -> None:
    r = _cli("glove", "render", *args)
    assert r.returncode != 0
    assert msg in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("mode", ["--sim", "--emulator"])
def test_glove_test_pulses_each_motor(mode: str) -> None:
    for _attempt in range(3):
        r = _cli("glove", "test", mode, "--pulse-ms", "30", "--gap-ms", "10")
        out = json.loads(r.stdout)
        # A stall of this loaded machine may trip the watchdog: reported, never silent.
        assert all(m["ok"] or m["interrupted"] for m in out["motors"]), r.stdout
        if out["ok"]:
            break
    assert r.returncode == 0, r.stderr
    assert out["ok"] is True
    assert [m["name"] for m in out["motors"]] == EXPECTED_NAMES
    assert all(m["acknowledged"] and m["others_off"] for m in out["motors"])
    assert all(m["held"] and not m["interrupted"] and m["ok"] for m in out["motors"])
    if mode == "--emulator":  # the host's own receive errors are reported
        assert out["host_rx_errors"] == {"crc": 0, "truncated": 0, "unknown_type": 0, "garbage": 0}
        assert out["device"]["actuator"] == "voice-coil"


def test_glove_test_refuses_a_device_of_another_actuator(tmp_path: Path) -> None:
    with GloveEmulator(tmp_path / "glove", actuator=Actuator.ERM) as emu:
        r = _cli("glove", "test", "--port", emu.port, "--profile", "LRA", "--pulse-ms", "30")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert "drives erm actuators, but the profile is lra" in r.stderr
    assert "--profile LRA" in r.stderr


def test_glove_test_fails_when_a_motor_does_not_apply(tmp_path: Path) -> None:
    with GloveEmulator(tmp_path / "glove", dead_channels={3}) as emu:
        r = _cli("glove", "test", "--port", emu.port, "--pulse-ms", "30", "--gap-ms", "10")
    assert r.returncode != 0
    out = json.loads(r.stdout)
    assert out["ok"] is False
    assert [m["ok"] for m in out["motors"]] == [True, True, True, False, True, True]
    assert out["motors"][3]["applied_at_end"] == 0.0
    assert "thumb_root" in r.stderr


def test_glove_test_needs_one_device() -> None:
    r = _cli("glove", "test")
    assert r.returncode == 2 and "--port" in r.stderr
