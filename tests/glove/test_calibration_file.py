"""Per-subject calibration profiles and the pulse routine."""

from __future__ import annotations

from pathlib import Path

import pytest

from cathsense.render import MOTOR_NAMES, calibration_sequence, get_profile
from cathsense.render.calibration_file import (
    CalibrationFileError,
    calibration_to_toml,
    load_calibration,
    parse_calibration,
)
from cathsense.render.vibrotactile import Calibration, MotorCalibration

GOOD = """\
subject = "S07"
actuator = "lra"
k_Hz_per_Nmm = 3.5
saturation_Nmm = 90.0

[motors.palm_centre]
threshold_Nmm = 4.0
gain = 0.8

[motors.thumb_root]
threshold_Nmm = 7.5
"""


def test_parse_valid_profile() -> None:
    cf = parse_calibration(GOOD, "s07.toml")
    assert cf.calibration.subject == "S07"
    assert cf.actuator == "LRA"
    assert cf.calibration.motor("palm_centre") == MotorCalibration(4.0, 0.8)
    assert cf.calibration.motor("thumb_root") == MotorCalibration(7.5, 1.0)
    assert cf.calibration.motor("thenar_eminence") == MotorCalibration()
    s = cf.settings()
    assert s.profile.name == "LRA" and s.k_Hz_per_Nmm == 3.5 and s.saturation_Nmm == 90.0
    assert cf.settings("voice-coil").profile.name == "voice-coil"


def test_round_trip_through_toml(tmp_path: Path) -> None:
    cal = Calibration(
        tuple(MotorCalibration(1.0 + i, 0.5 + 0.1 * i) for i in range(6)), subject="S1"
    )
    p = tmp_path / "s1.toml"
    p.write_text(calibration_to_toml(cal, "ERM"))
    cf = load_calibration(p)
    assert cf.calibration == cal and cf.actuator == "ERM"


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (GOOD.replace("gain = 0.8", "gain = -1.0"), r"s\.toml:8: motors\.palm_centre\.gain"),
        (
            GOOD.replace("threshold_Nmm = 7.5", "threshold_Nmm = 95"),
            r"s\.toml:11: motors\.thumb_root\.threshold_Nmm",
        ),
        (GOOD.replace("[motors.thumb_root]", "[motors.pinky]"), r"s\.toml:10: motors\.pinky"),
        (GOOD.replace("gain = 0.8", "gian = 0.8"), r"s\.toml:8: motors\.palm_centre\.gian"),
        (GOOD.replace('actuator = "lra"', 'actuator = "piezo"'), r"s\.toml:2: actuator"),
        (GOOD.replace("k_Hz_per_Nmm = 3.5", 'k_Hz_per_Nmm = "x"'), r"s\.toml:3: k_Hz_per_Nmm"),
        (
            GOOD.replace("saturation_Nmm = 90.0", "saturation_Nmm = nan"),
            r"s\.toml:4: saturation_Nmm",
        ),
        ("colour = 1\n" + GOOD, r"s\.toml:1: colour: unknown key"),
        (GOOD + "colour = 1\n", r"s\.toml:12: motors\.thumb_root\.colour: unknown key"),
        (GOOD.replace('subject = "S07"', ""), r"s\.toml: subject: required"),
        (GOOD.replace("gain = 0.8", "gain = "), r"s\.toml: invalid TOML"),
    ],
)
def test_errors_name_file_line_and_field(text: str, pattern: str) -> None:
    with pytest.raises(CalibrationFileError, match=pattern):
        parse_calibration(text, "s.toml")


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(CalibrationFileError, match=r"nope\.toml"):
        load_calibration(tmp_path / "nope.toml")


def test_calibration_routine_pulses_each_motor_in_turn() -> None:
    prof = get_profile("ERM")
    seq = calibration_sequence(prof, pulse_s=0.2, gap_s=0.1, levels=(0.5, 1.0))
    assert [p.channel for p in seq] == [c for c in range(6) for _ in range(2)]
    for p in seq:
        assert [c for c, a in enumerate(p.command.amplitude) if a > 0] == [p.channel]
        assert p.command.amplitude[p.channel] == pytest.approx(p.level)
    starts = [p.start_s for p in seq]
    assert starts == pytest.approx([0.3 * k for k in range(12)])
    assert len(MOTOR_NAMES) == 6
    with pytest.raises(ValueError, match="pulse_s"):
        calibration_sequence(prof, pulse_s=0.01)
    with pytest.raises(ValueError, match="levels"):
        calibration_sequence(prof, levels=(0.0,))
