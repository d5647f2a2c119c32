"""Time-multiplexed rendering: smoothing delay, multi-unit policies, unit cue, safety."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cathsense.render import (
    ALL_OFF,
    GloveCommand,
    RenderSettings,
    RenderState,
    UnitTorque,
    get_profile,
    render_sequence,
    render_torque,
    smoothing_group_delay_s,
    step,
)

DT = 0.001


def _unit(i: int, x_Nmm: float = 0, y_Nmm: float = 0, z_Nmm: float = 0) -> UnitTorque:
    return UnitTorque(i, np.array([x_Nmm, y_Nmm, z_Nmm]) * 1e-3)


def _which_unit(cmd: GloveCommand, patterns: dict[int, tuple[bool, ...]]) -> int | None:
    if cmd == ALL_OFF:
        return None
    hits = [u for u, pat in patterns.items() if cmd.active == pat]
    assert len(hits) == 1, cmd
    return hits[0]


def test_smoothing_group_delay_measured_on_a_ramp() -> None:
    # Frequency coding is linear in |M| inside the band: the output lag on a ramp is the
    # filter's group delay, measured here from the rendered frequencies.
    s = RenderSettings(unit_cue=False, smoothing_tau_s=0.004, k_Hz_per_Nmm=4.0)
    rate_Nmm_s = 1000.0
    times = np.arange(0, 0.06, DT)  # stays below saturation and the band top
    samples = [[_unit(1, 20.0 + rate_Nmm_s * t)] for t in times]
    out = render_sequence(s, samples, times)
    f_last = out[-1].frequency_Hz[0]
    lag_s = (20.0 + rate_Nmm_s * times[-1] - f_last / 4.0) / rate_Nmm_s
    expected = smoothing_group_delay_s(0.004, DT)
    assert lag_s == pytest.approx(expected, rel=1e-3)
    assert lag_s <= 0.005
    # No smoothing: no lag at all.
    s0 = RenderSettings(unit_cue=False, smoothing_tau_s=0.0)
    f0 = render_sequence(s0, samples, times)[-1].frequency_Hz[0]
    assert f0 == pytest.approx(4.0 * (20.0 + rate_Nmm_s * times[-1]), rel=1e-12)


def test_group_delay_bounded_by_tau_for_any_step() -> None:
    for dt in (1e-4, 1e-3, 5e-3, 2e-2):
        assert smoothing_group_delay_s(0.005, dt) <= 0.005


def _run(s: RenderSettings, units: list[UnitTorque], duration: float) -> list[GloveCommand]:
    times = np.arange(0, duration, DT)
    return render_sequence(s, [units] * len(times), times)


def _slots(cmds: list[GloveCommand], patterns: dict[int, tuple[bool, ...]]) -> list[int]:
    """Sequence of units rendered, collapsing repeats and gaps."""
    seq: list[int] = []
    for c in cmds:
        u = _which_unit(c, patterns)
        if u is not None and (not seq or seq[-1] != u):
            seq.append(u)
    return seq


UNITS = [_unit(1, x_Nmm=60), _unit(2, y_Nmm=20), _unit(3, z_Nmm=-40)]
PATTERNS = {
    1: (True, False, False, False, False, False),
    2: (False, False, True, False, False, False),
    3: (False, False, False, False, False, True),
}


def test_policy_largest_first_cycles_by_magnitude() -> None:
    s = RenderSettings(policy="largest", unit_cue=False, dwell_s=0.1)
    assert _slots(_run(s, UNITS, 0.65), PATTERNS) == [1, 3, 2, 1, 3, 2, 1]


def test_policy_distal_first_cycles_tip_to_base() -> None:
    s = RenderSettings(policy="distal", unit_cue=False, dwell_s=0.1)
    assert _slots(_run(s, UNITS, 0.65), PATTERNS) == [3, 2, 1, 3, 2, 1, 3]


def test_policy_selected_renders_only_that_unit() -> None:
    s = RenderSettings(policy="selected", selected_unit=2, unit_cue=False, dwell_s=0.1)
    assert _slots(_run(s, UNITS, 0.5), PATTERNS) == [2]
    # The selected unit not in contact: all off even though others are.
    s3 = RenderSettings(policy="selected", selected_unit=3, unit_cue=False)
    assert all(c == ALL_OFF for c in _run(s3, UNITS[:2], 0.1))


def test_insignificant_units_are_not_rendered() -> None:
    s = RenderSettings(unit_cue=False)
    quiet = UnitTorque(3, np.array([0, 0, -0.08]), significant=False)
    cmds = _run(s, [UNITS[1], quiet], 0.3)
    assert _slots(cmds, PATTERNS) == [2]


@pytest.mark.parametrize("unit", [1, 2, 3, 4])
def test_unit_cue_gives_i_pulses_for_unit_i(unit: int) -> None:
    s = RenderSettings(profile=get_profile("LRA"), dwell_s=0.3)
    u = UnitTorque(unit, np.array([0.03, 0, 0]))
    cmds = _run(s, [u], s.cue_duration_s(unit) + 0.1)
    on = [c.amplitude[0] > 0 for c in cmds]
    rising = sum(1 for a, b in zip([False, *on], on, strict=False) if b and not a)
    # i pulses, then the torque itself switches on once more after the gap.
    assert rising == unit + 1
    # During the cue the pulses are at full calibrated amplitude; after it, the torque's.
    steady = render_torque([0.03, 0, 0], s)
    assert cmds[-1].amplitude[0] == pytest.approx(steady.amplitude[0])
    assert cmds[1].amplitude[0] == 1.0 > steady.amplitude[0]


def test_single_unit_continues_without_repeating_the_cue() -> None:
    s = RenderSettings(dwell_s=0.1)
    u = UnitTorque(2, np.array([0.03, 0, 0]))
    cmds = _run(s, [u], 1.0)
    on = [c.amplitude[0] > 0 for c in cmds]
    rising = sum(1 for a, b in zip([False, *on], on, strict=False) if b and not a)
    assert rising == 3  # 2 cue pulses + the torque, then continuous
    assert all(on[int((s.cue_duration_s(2) + 0.005) / DT) :])


def test_switching_units_cues_the_new_unit() -> None:
    s = RenderSettings(policy="distal", dwell_s=0.2)
    cmds = _run(s, [UNITS[0], UNITS[2]], 2 * (s.cue_duration_s(3) + 0.2) + 0.05)
    t_switch = int((s.cue_duration_s(3) + 0.2) / DT) + 1
    # Unit 1's slot starts with one pulse of its own pattern, then a pause.
    assert cmds[t_switch].active == PATTERNS[1]
    pause = t_switch + int((s.cue_on_s + 0.01) / DT)
    assert cmds[pause] == ALL_OFF


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_sample_is_all_off_and_resets(bad: float) -> None:
    s = RenderSettings(unit_cue=False)
    state, cmd = step(s, RenderState(), [UNITS[0]], 0.0)
    assert cmd != ALL_OFF
    broken = UnitTorque(2, np.array([bad, 0.0, 0.0]))
    state, cmd = step(s, state, [UNITS[0], broken], DT)
    assert cmd == ALL_OFF
    assert state.filtered == () and state.unit is None


def test_bad_inputs_raise_naming_the_field() -> None:
    s = RenderSettings()
    state, _ = step(s, RenderState(), [UNITS[0]], 1.0)
    with pytest.raises(ValueError, match="t_s"):
        step(s, state, [UNITS[0]], 0.5)
    with pytest.raises(ValueError, match="t_s"):
        step(s, state, [UNITS[0]], math.nan)
    with pytest.raises(ValueError, match="appears twice"):
        step(s, state, [UNITS[0], UNITS[0]], 2.0)
    with pytest.raises(ValueError, match="unit"):
        UnitTorque(0, np.zeros(3))
    with pytest.raises(ValueError, match="torque_base_Nm"):
        UnitTorque(1, np.zeros(2))
    with pytest.raises(ValueError, match="times_s"):
        render_sequence(s, [[UNITS[0]]], [0.0, 1.0])
