"""Static mapping (PHYSICS.md §5): signed axes → motors, dead zone, saturation, coding."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cathsense.render import (
    ALL_OFF,
    MOTOR_NAMES,
    PROFILES,
    Calibration,
    GloveCommand,
    MotorCalibration,
    RenderSettings,
    get_profile,
    motor_axis,
    motor_channel,
    render_torque,
)
from tests.tolerances import EXACT

# The table of PHYSICS.md §5, written out independently of the code's layout module.
TABLE = {
    (0, +1): "palm_centre",
    (0, -1): "index_fingertip",
    (1, +1): "little_finger_root",
    (1, -1): "thumb_root",
    (2, +1): "middle_finger_root",
    (2, -1): "thenar_eminence",
}


@pytest.mark.parametrize("profile", list(PROFILES))
@pytest.mark.parametrize(("axis", "sign"), list(TABLE))
def test_each_signed_axis_drives_exactly_its_motor(profile: str, axis: int, sign: int) -> None:
    torque = np.zeros(3)
    torque[axis] = sign * 0.040  # 40 N·mm, well inside threshold..saturation
    cmd = render_torque(torque, RenderSettings(profile=get_profile(profile)))
    on = [MOTOR_NAMES[c] for c in range(6) if cmd.amplitude[c] > 0]
    assert on == [TABLE[(axis, sign)]]
    ch = MOTOR_NAMES.index(TABLE[(axis, sign)])
    assert cmd.frequency_Hz[ch] > 0
    assert all(cmd.frequency_Hz[c] == 0 for c in range(6) if c != ch)
    assert motor_channel(axis, sign > 0) == ch
    assert motor_axis(ch) == (axis, sign)


@settings(derandomize=True, max_examples=200)
@given(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_one_motor_per_pair_and_sign_selects(torque: list[float]) -> None:
    cmd = render_torque(torque, RenderSettings())
    for axis in range(3):
        plus, minus = cmd.amplitude[2 * axis], cmd.amplitude[2 * axis + 1]
        assert plus == 0 or minus == 0
        m_Nmm = abs(torque[axis]) * 1e3
        if m_Nmm > 5.0:  # default threshold
            assert (plus > 0) == (torque[axis] > 0)
            assert (minus > 0) == (torque[axis] < 0)
        else:
            assert plus == minus == 0


def test_dead_zone_is_per_motor_threshold() -> None:
    motors = [MotorCalibration(threshold_Nmm=t, gain=1.0) for t in (2, 3, 4, 5, 6, 7)]
    s = RenderSettings(calibration=Calibration(tuple(motors)))
    for ch, thr in enumerate((2, 3, 4, 5, 6, 7)):
        axis, sign = motor_axis(ch)
        below = np.zeros(3)
        below[axis] = sign * thr * 0.999e-3
        above = np.zeros(3)
        above[axis] = sign * thr * 1.001e-3
        assert render_torque(below, s) == ALL_OFF
        assert render_torque(above, s).amplitude[ch] > 0


def test_frequency_coding_is_k_times_torque_clamped_to_band() -> None:
    s = RenderSettings(profile=get_profile("voice-coil"), k_Hz_per_Nmm=4.0)
    lo, hi = s.profile.band_Hz
    for m_Nmm in (12.0, 30.0, 75.0, 99.0):
        f = render_torque([m_Nmm * 1e-3, 0, 0], s).frequency_Hz[0]
        assert math.isclose(f, 4.0 * m_Nmm, rel_tol=EXACT)
    # Just above the 5 N·mm threshold k·|M| = 24 Hz is below the band: clamped up.
    assert render_torque([6e-3, 0, 0], s).frequency_Hz[0] == lo
    # Past the band and past saturation: clamped to f_max.
    assert render_torque([0.2, 0, 0], s).frequency_Hz[0] == hi


def test_amplitude_coding_ramps_and_saturates() -> None:
    s = RenderSettings(profile=get_profile("LRA"), saturation_Nmm=80.0)
    amps = [render_torque([0, m * 1e-3, 0], s).amplitude[2] for m in (10, 30, 50, 70)]
    assert all(a < b for a, b in itertools.pairwise(amps))
    at_sat = render_torque([0, 0.080, 0], s).amplitude[2]
    beyond = render_torque([0, 0.500, 0], s).amplitude[2]
    assert at_sat == beyond == 1.0
    # LRA: frequency fixed at resonance whatever the torque.
    assert {render_torque([0, m * 1e-3, 0], s).frequency_Hz[2] for m in (10, 50)} == {175.0}


def test_amplitude_quantised_to_resolution_and_never_zero_when_on() -> None:
    s = RenderSettings(profile=get_profile("LRA"))
    levels = s.profile.amplitude_levels
    for m in np.linspace(5.01, 120, 40):
        a = render_torque([0, 0, m * 1e-3], s).amplitude[4]
        assert a > 0
        assert abs(a * (levels - 1) - round(a * (levels - 1))) < 1e-9


def test_erm_frequency_follows_amplitude_and_minimum_drive() -> None:
    s = RenderSettings(profile=get_profile("ERM"))
    cmd = render_torque([-5.5e-3, 0, 0], s)  # just above threshold
    a, f = cmd.amplitude[1], cmd.frequency_Hz[1]
    assert a >= s.profile.amplitude_min
    assert math.isclose(f, max(s.profile.band_Hz[0], 200.0 * a), rel_tol=EXACT)


def test_both_coding_sets_frequency_and_amplitude() -> None:
    s = RenderSettings(profile=get_profile("voice-coil"), coding="both")
    c1, c2 = (render_torque([0.03 * k, 0, 0], s) for k in (1, 2))
    assert c2.frequency_Hz[0] > c1.frequency_Hz[0]
    assert c2.amplitude[0] > c1.amplitude[0]


def test_gain_scales_amplitude() -> None:
    cal = Calibration(tuple(MotorCalibration(5.0, 0.5) for _ in range(6)))
    s = RenderSettings(profile=get_profile("voice-coil"), calibration=cal)
    assert math.isclose(render_torque([0.05, 0, 0], s).amplitude[0], 128 / 255, rel_tol=EXACT)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_torque_renders_all_off(bad: float) -> None:
    assert render_torque([0.05, bad, 0.05], RenderSettings()) == ALL_OFF


def test_glove_command_refuses_non_finite_and_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"amplitude\[2\]"):
        GloveCommand((0.0,) * 6, (0, 0, math.nan, 0, 0, 0))
    with pytest.raises(ValueError, match=r"frequency_Hz\[0\]"):
        GloveCommand((-1.0, 0, 0, 0, 0, 0), (0.0,) * 6)
    with pytest.raises(ValueError, match=r"amplitude\[5\]"):
        GloveCommand((0.0,) * 6, (0, 0, 0, 0, 0, 1.5))
    with pytest.raises(ValueError, match="needs 6"):
        GloveCommand((0.0,) * 5, (0.0,) * 5)


def test_settings_bad_inputs_name_the_field() -> None:
    with pytest.raises(ValueError, match="smoothing_tau_s"):
        RenderSettings(smoothing_tau_s=0.006)
    with pytest.raises(ValueError, match="coding"):
        RenderSettings(profile=get_profile("LRA"), coding="frequency")
    with pytest.raises(ValueError, match="selected_unit"):
        RenderSettings(policy="selected")
    with pytest.raises(ValueError, match="policy"):
        RenderSettings(policy="random")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="k_Hz_per_Nmm"):
        RenderSettings(k_Hz_per_Nmm=math.nan)
    with pytest.raises(ValueError, match="cue_on_s"):
        RenderSettings(profile=get_profile("ERM"), cue_on_s=0.01)
    with pytest.raises(ValueError, match=r"thumb_root\.threshold_Nmm"):
        motors = (
            [MotorCalibration()] * 3
            + [MotorCalibration(threshold_Nmm=150)]
            + [MotorCalibration()] * 2
        )
        RenderSettings(calibration=Calibration(tuple(motors)))
    with pytest.raises(ValueError, match="gain"):
        MotorCalibration(gain=0.0)
    with pytest.raises(ValueError, match="torque_base_Nm"):
        render_torque([1.0, 2.0], RenderSettings())
    with pytest.raises(ValueError, match="profile"):
        get_profile("piezo")
