"""Vibrotactile rendering (PHYSICS.md §5): contact torques → six motor commands.

Pure code. The input per sample is a list of :class:`UnitTorque` (one per unit the
estimator reports); the output is a :class:`GloveCommand` of six (frequency Hz,
amplitude 0–1) pairs on the layout of :mod:`cathsense.render.layout`.

Mapping of one torque M (base frame {0}, shown in N·mm), per axis a:
  * the sign of M_a picks the motor of the pair, the other one is off;
  * |M_a| ≤ threshold of that motor (per-subject calibration) → off (dead zone);
  * x = min(|M_a|, saturation_Nmm) (saturation);
  * coding "frequency": f = clamp(k·x, band), amplitude = gain (article eq. 20);
    coding "amplitude": amplitude = clamp(gain·(a_min + (1 − a_min)·r), a_min, 1) with
    r = (x − threshold)/(saturation − threshold); frequency = the actuator's nominal one
    (an ERM's scales with amplitude); coding "both": frequency as in "frequency",
    amplitude as in "amplitude";
  * the amplitude is quantised to the actuator's resolution, never to zero while on.

Smoothing: each contacted unit's torque goes through a one-pole low-pass
y[n] = y[n−1] + α (x[n] − y[n−1]), α = 1 − exp(−Δt/τ), before the mapping. Its group
delay at low frequency is (1 − α)/α · Δt ≤ τ (→ τ as Δt → 0), and τ ≤ 5 ms is enforced
(:func:`smoothing_group_delay_s`). The first sample a unit appears with passes through.

Several units in contact are rendered one at a time, in slots. A slot starts with
the unit-identity cue (i pulses of that unit's own motor pattern, at full calibrated
amplitude, for unit i), then renders the unit's torque for ``dwell_s``. The next slot
goes to the next unit of the policy's order not yet shown in this cycle: "largest"
(largest |M| first), "distal" (highest unit number first), or "selected" (only
``selected_unit``). A unit that stays the only one continues without a new cue. A unit
that takes over because the shown unit left contact is not cued again if it was in
contact within the last ``cue_memory_s`` (a reported unit that flickers between two
neighbours would otherwise restart the cue, and its pauses, on every flicker).

Contact presence is always felt (``presence``, on by default). While the estimator
reports a contact — a unit is passed with ``significant`` — the unit's rendering puts at
least the level threshold + ``presence_margin_Nmm`` (the motor's calibrated detection
threshold plus a margin, N·mm) on the motor of the torque's direction: the dominant
axis a = argmax |M_a| and the motor of its sign. A component already above that level is
rendered as it is; the other axes as the mapping says. Where the torque is tiny
(|M| < ``PRESENCE_TINY_Nm``, its direction is numerical noise) the last direction shown
is kept, and before any direction was known the palm centre (+x) is used. The unit-identity
cue's pulses get the same floor (at cue amplitude); the cue's pauses stay off (each at most
cue_off_s + cue_gap_s, 160 ms by default, only in the cue at the start of a slot) so that
its pulses stay countable.
When the estimator releases the contact (no significant unit) the command is all-off on
that same sample: the glove is off one sample after the release (≤ 1 ms at 1 kHz, far
within the 20 ms budget; the actuator's own spin-down, ``latency_s``, comes on top).
The floor is why a light contact that the torque would render below threshold still
says "contact": the glove never says "free" while the estimator reports a contact.

Safety: any non-finite torque in a sample renders all-off and resets the state
(it is treated as no contact); GloveCommand refuses non-finite values outright.

The command types are :mod:`cathsense.render.commands`, the calibration routine's pulses
:mod:`cathsense.render.pulses`; both are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from cathsense.render.actuators import (
    CODINGS,
    PROFILES,
    ActuatorProfile,
    Coding,
    quantise_amplitude,
)
from cathsense.render.commands import ALL_OFF, GloveCommand, MotorCommand, UnitTorque
from cathsense.render.layout import MOTOR_NAMES, N_MOTORS
from cathsense.render.pulses import Pulse, calibration_sequence
from cathsense.util.types import FloatArray

Policy = Literal["largest", "distal", "selected"]
POLICIES: tuple[str, ...] = ("largest", "distal", "selected")
MAX_SMOOTHING_DELAY_S = 0.005
#: below this |M| (N·m) the torque's direction is not used for the presence floor
PRESENCE_TINY_Nm = 1e-9


@dataclass(frozen=True)
class MotorCalibration:
    """Per-subject, per-motor: detection threshold (N·mm) and amplitude gain (> 0)."""

    threshold_Nmm: float = 5.0
    gain: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold_Nmm) and self.threshold_Nmm >= 0):
            raise ValueError(f"threshold_Nmm: must be finite and >= 0 (got {self.threshold_Nmm})")
        if not (math.isfinite(self.gain) and 0 < self.gain <= 10):
            raise ValueError(f"gain: must lie in (0, 10] (got {self.gain})")


@dataclass(frozen=True)
class Calibration:
    """A subject's calibration: one MotorCalibration per channel (MOTOR_NAMES order)."""

    motors: tuple[MotorCalibration, ...] = (MotorCalibration(),) * N_MOTORS
    subject: str = "default"

    def __post_init__(self) -> None:
        if len(self.motors) != N_MOTORS:
            raise ValueError(f"motors: needs {N_MOTORS} entries (got {len(self.motors)})")

    def motor(self, name: str) -> MotorCalibration:
        return self.motors[MOTOR_NAMES.index(name)]


@dataclass(frozen=True)
class RenderSettings:
    """Everything the renderer needs besides the samples. Validated on construction.

    k_Hz_per_Nmm: the article's k in f = k·|M|; saturation_Nmm: |M| above which the drive
    is at full scale; coding: None = the profile's default; smoothing_tau_s: low-pass
    time constant (≤ 5 ms); dwell_s: how long one unit is rendered before the next;
    cue_on_s / cue_off_s / cue_gap_s: unit-cue pulse, pause and pause before the torque;
    presence: render at least threshold + presence_margin_Nmm (N·mm, > 0) on the motor of
    the torque's direction while a unit is in contact (module docstring); cue_memory_s:
    a unit back in contact within this time of its last contact is not cued again when
    it takes over from a unit that left contact.
    """

    profile: ActuatorProfile = field(default_factory=lambda: PROFILES["voice-coil"])
    calibration: Calibration = field(default_factory=Calibration)
    k_Hz_per_Nmm: float = 4.0
    saturation_Nmm: float = 100.0
    coding: Coding | None = None
    policy: Policy = "largest"
    selected_unit: int | None = None
    smoothing_tau_s: float = 0.004
    unit_cue: bool = True
    dwell_s: float = 0.5
    cue_on_s: float = 0.06
    cue_off_s: float = 0.06
    cue_gap_s: float = 0.10
    presence: bool = True
    presence_margin_Nmm: float = 2.5
    cue_memory_s: float = 1.0

    def __post_init__(self) -> None:
        def finite_pos(name: str, v: float, allow_zero: bool = False) -> None:
            ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
            if not ok:
                raise ValueError(f"{name}: must be finite and {'>=' if allow_zero else '>'} 0")

        finite_pos("k_Hz_per_Nmm", self.k_Hz_per_Nmm)
        finite_pos("saturation_Nmm", self.saturation_Nmm)
        finite_pos("smoothing_tau_s", self.smoothing_tau_s, allow_zero=True)
        finite_pos("dwell_s", self.dwell_s)
        finite_pos("cue_gap_s", self.cue_gap_s, allow_zero=True)
        finite_pos("presence_margin_Nmm", self.presence_margin_Nmm)
        finite_pos("cue_memory_s", self.cue_memory_s, allow_zero=True)
        if self.smoothing_tau_s > MAX_SMOOTHING_DELAY_S:
            raise ValueError(
                f"smoothing_tau_s: {self.smoothing_tau_s} s exceeds the "
                f"{MAX_SMOOTHING_DELAY_S * 1e3:g} ms delay budget"
            )
        for name in ("cue_on_s", "cue_off_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= self.profile.latency_s and v > 0):
                raise ValueError(
                    f"{name}: must be >= the {self.profile.name} latency "
                    f"({self.profile.latency_s} s) so pulses stay distinct (got {v})"
                )
        coding = self.effective_coding
        if coding not in CODINGS:
            raise ValueError(f"coding: must be one of {CODINGS} (got {coding!r})")
        if coding != "amplitude" and not self.profile.frequency_settable:
            raise ValueError(
                f"coding: {coding!r} needs a settable frequency; {self.profile.name} has none"
            )
        if self.policy not in POLICIES:
            raise ValueError(f"policy: must be one of {POLICIES} (got {self.policy!r})")
        if self.policy == "selected" and (self.selected_unit is None or self.selected_unit < 1):
            raise ValueError("selected_unit: policy 'selected' needs a unit number >= 1")
        for ch, mc in enumerate(self.calibration.motors):
            if mc.threshold_Nmm >= self.saturation_Nmm:
                raise ValueError(
                    f"calibration.{MOTOR_NAMES[ch]}.threshold_Nmm: {mc.threshold_Nmm} must be "
                    f"below saturation_Nmm ({self.saturation_Nmm})"
                )

    @property
    def effective_coding(self) -> str:
        return self.profile.coding if self.coding is None else self.coding

    def cue_duration_s(self, pulses: int) -> float:
        return pulses * (self.cue_on_s + self.cue_off_s) + self.cue_gap_s if pulses > 0 else 0.0


def _code_motor(mag_Nmm: float, ch: int, s: RenderSettings, cue: bool) -> tuple[float, float]:
    cal = s.calibration.motors[ch]
    if not mag_Nmm > cal.threshold_Nmm:
        return 0.0, 0.0
    p = s.profile
    lo, hi = p.band_Hz
    x = min(mag_Nmm, s.saturation_Nmm)
    coding = s.effective_coding
    if coding == "frequency" or cue:
        amp = min(1.0, cal.gain)
    else:
        ramp = (x - cal.threshold_Nmm) / (s.saturation_Nmm - cal.threshold_Nmm)
        amp = cal.gain * (p.amplitude_min + (1.0 - p.amplitude_min) * ramp)
    amp = quantise_amplitude(min(1.0, max(p.amplitude_min, amp)), p.amplitude_levels)
    if coding == "amplitude":
        f = p.nominal_frequency_Hz * amp if p.frequency_tracks_amplitude else p.nominal_frequency_Hz
    else:
        f = s.k_Hz_per_Nmm * x
    return min(hi, max(lo, f)), amp


def render_torque(
    torque_base_Nm: Sequence[float] | FloatArray, settings: RenderSettings, cue: bool = False
) -> GloveCommand:
    """Steady-state map of one torque (3,) N·m in frame {0} → GloveCommand (no smoothing).

    ``cue=True`` renders the same motors at full calibrated amplitude (unit-cue pulse).
    A non-finite component renders all-off.
    """
    if len(torque_base_Nm) != 3:
        raise ValueError(f"torque_base_Nm: must have 3 components (got {len(torque_base_Nm)})")
    m = [float(torque_base_Nm[0]) * 1e3, float(torque_base_Nm[1]) * 1e3]
    m.append(float(torque_base_Nm[2]) * 1e3)
    if not (math.isfinite(m[0]) and math.isfinite(m[1]) and math.isfinite(m[2])):
        return ALL_OFF
    freq = [0.0] * N_MOTORS
    amp = [0.0] * N_MOTORS
    for axis in range(3):
        v = m[axis]
        if v == 0.0:
            continue
        ch = 2 * axis if v > 0.0 else 2 * axis + 1
        freq[ch], amp[ch] = _code_motor(abs(v), ch, settings, cue)
        if amp[ch] == 0.0:
            freq[ch] = 0.0
    return GloveCommand(tuple(freq), tuple(amp))


def presence_level_Nmm(settings: RenderSettings, channel: int) -> float:
    """The least |M_a| (N·mm) rendered on ``channel`` while a contact is reported."""
    return settings.calibration.motors[channel].threshold_Nmm + settings.presence_margin_Nmm


def presence_channel(torque_base_Nm: Sequence[float] | FloatArray, previous: int | None) -> int:
    """The motor of the torque's direction: the dominant axis and its sign; ``previous``
    (or channel 0, +x) where the torque is tiny (< PRESENCE_TINY_Nm)."""
    m = [abs(float(torque_base_Nm[a])) for a in range(3)]
    if not math.sqrt(m[0] ** 2 + m[1] ** 2 + m[2] ** 2) >= PRESENCE_TINY_Nm:
        return 0 if previous is None else previous
    axis = max(range(3), key=lambda a: m[a])
    return 2 * axis if float(torque_base_Nm[axis]) > 0.0 else 2 * axis + 1


def with_presence(
    cmd: GloveCommand, channel: int, settings: RenderSettings, cue: bool = False
) -> GloveCommand:
    """``cmd`` with ``channel`` driven at least as the mapping drives the presence level.

    The mapping is non-decreasing in |M_a| (frequency and amplitude), so the element-wise
    maximum with the level's command is the mapping of max(|M_a|, level)."""
    floor_f, floor_a = _code_motor(presence_level_Nmm(settings, channel), channel, settings, cue)
    f, a = cmd.frequency_Hz[channel], cmd.amplitude[channel]
    if f >= floor_f and a >= floor_a:
        return cmd
    freq, amp = list(cmd.frequency_Hz), list(cmd.amplitude)
    freq[channel], amp[channel] = max(f, floor_f), max(a, floor_a)
    freq[channel ^ 1], amp[channel ^ 1] = 0.0, 0.0  # one motor of a pair at a time
    return GloveCommand(tuple(freq), tuple(amp))


# --- smoothing ----------------------------------------------------------------------------


def smoothing_alpha(tau_s: float, dt_s: float) -> float:
    """Gain α of the one-pole low-pass for time constant ``tau_s`` and step ``dt_s``."""
    if tau_s <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt_s / tau_s)


def smoothing_group_delay_s(tau_s: float, dt_s: float) -> float:
    """Low-frequency group delay (1 − α)/α · Δt of the smoothing filter, in s (≤ τ)."""
    a = smoothing_alpha(tau_s, dt_s)
    return (1.0 - a) / a * dt_s if a > 0 else math.inf


# --- time-multiplexed renderer ------------------------------------------------------------


@dataclass(frozen=True)
class RenderState:
    """Renderer state between samples (start with ``RenderState()``).

    filtered: (unit, smoothed torque N·m) per contacted unit; unit: the unit being
    rendered; slot_start_s / cue_pulses: its slot; visited: units shown this cycle;
    presence_channel: the motor of the last direction the presence floor used;
    last_seen: (unit, time s) each unit was last in contact.
    """

    t_s: float | None = None
    filtered: tuple[tuple[int, tuple[float, float, float]], ...] = ()
    unit: int | None = None
    slot_start_s: float = 0.0
    cue_pulses: int = 0
    visited: tuple[int, ...] = ()
    presence_channel: int | None = None
    last_seen: tuple[tuple[int, float], ...] = ()


def _order(
    eligible: list[int], filtered: dict[int, tuple[float, float, float]], policy: str
) -> list[int]:
    if policy == "largest":
        # Ties go to the more distal unit, which is the more likely contact (PHYSICS.md §4b).
        return sorted(eligible, key=lambda u: (-math.hypot(*filtered[u]), -u))
    return sorted(eligible, reverse=True)


def step(
    settings: RenderSettings, state: RenderState, units: Sequence[UnitTorque], t_s: float
) -> tuple[RenderState, GloveCommand]:
    """Advance the renderer to time ``t_s`` (s, non-decreasing) with this sample's units."""
    if not math.isfinite(t_s):
        raise ValueError(f"t_s: must be finite (got {t_s})")
    if state.t_s is not None and t_s < state.t_s:
        raise ValueError(f"t_s: time went backwards ({t_s} < {state.t_s})")
    seen: set[int] = set()
    contacted: dict[int, tuple[float, float, float]] = {}
    for u in units:
        if u.unit in seen:
            raise ValueError(f"units: unit {u.unit} appears twice in one sample")
        seen.add(u.unit)
        tq = u.torque_base_Nm
        x, y, z = float(tq[0]), float(tq[1]), float(tq[2])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return RenderState(t_s=t_s), ALL_OFF  # no contact, and forget the filters
        if u.significant:
            contacted[u.unit] = (x, y, z)

    previous = dict(state.filtered)
    alpha = 1.0 if state.t_s is None else smoothing_alpha(settings.smoothing_tau_s, t_s - state.t_s)
    filtered: dict[int, tuple[float, float, float]] = {}
    for unit, x3 in contacted.items():
        y3 = previous.get(unit)
        if y3 is None:
            filtered[unit] = x3
        else:
            filtered[unit] = (
                y3[0] + alpha * (x3[0] - y3[0]),
                y3[1] + alpha * (x3[1] - y3[1]),
                y3[2] + alpha * (x3[2] - y3[2]),
            )
    ftuple = tuple(filtered.items())

    if settings.policy == "selected":
        eligible = [settings.selected_unit] if settings.selected_unit in filtered else []
    else:
        eligible = list(filtered)
    seen_at = dict(state.last_seen)
    recent = {unit for unit, ts in seen_at.items() if t_s - ts <= settings.cue_memory_s}
    for unit in filtered:
        seen_at[unit] = t_s
    last_seen = tuple(sorted(seen_at.items()))
    if not eligible:
        kept = state.presence_channel
        off = RenderState(t_s=t_s, filtered=ftuple, presence_channel=kept, last_seen=last_seen)
        return off, ALL_OFF

    # the new state's fields as locals, one RenderState at the end (dataclasses.replace
    # cost ~4 µs a call, three a tick)
    shown, slot_start_s, cue_pulses = state.unit, state.slot_start_s, state.cue_pulses
    visited, kept = state.visited, state.presence_channel
    current = state.unit if state.unit in filtered and state.unit in eligible else None
    slot_over = (
        t_s - state.slot_start_s >= settings.cue_duration_s(state.cue_pulses) + settings.dwell_s
    )
    if current is None or slot_over:
        order = _order([u for u in eligible if u is not None], filtered, settings.policy)
        remaining = [u for u in order if u not in visited]
        if not remaining:
            visited, remaining = (), order
        pick = remaining[0]
        # the shown unit left contact and a unit that was in contact just before takes over
        took_over = current is None and state.unit is not None and pick in recent
        cue = pick if settings.unit_cue and pick != current and not took_over else 0
        shown, slot_start_s, cue_pulses, visited = pick, t_s, cue, (*visited, pick)

    assert shown is not None
    torque = filtered[shown]
    channel: int | None = None
    if settings.presence:
        channel = presence_channel(torque, state.presence_channel)
        kept = channel
    new = RenderState(t_s, ftuple, shown, slot_start_s, cue_pulses, visited, kept, last_seen)
    elapsed = t_s - new.slot_start_s
    cue = False
    if elapsed < settings.cue_duration_s(new.cue_pulses):
        period = settings.cue_on_s + settings.cue_off_s
        k = int(elapsed // period)
        if not (k < new.cue_pulses and elapsed - k * period < settings.cue_on_s):
            return new, ALL_OFF
        cue = True
    cmd = render_torque(torque, settings, cue=cue)
    if channel is not None:
        cmd = with_presence(cmd, channel, settings, cue)
    return new, cmd


def render_sequence(
    settings: RenderSettings,
    samples: Sequence[Sequence[UnitTorque]],
    times_s: Sequence[float] | FloatArray,
) -> list[GloveCommand]:
    """Run :func:`step` over ``samples`` at ``times_s`` (same length) from a fresh state."""
    if len(samples) != len(times_s):
        raise ValueError(f"times_s: {len(times_s)} times for {len(samples)} samples")
    state = RenderState()
    out: list[GloveCommand] = []
    for units, t in zip(samples, times_s, strict=True):
        state, cmd = step(settings, state, units, float(t))
        out.append(cmd)
    return out


__all__ = [
    "ALL_OFF",
    "MAX_SMOOTHING_DELAY_S",
    "MOTOR_NAMES",
    "N_MOTORS",
    "POLICIES",
    "Calibration",
    "GloveCommand",
    "MotorCalibration",
    "MotorCommand",
    "PRESENCE_TINY_Nm",
    "Policy",
    "Pulse",
    "RenderSettings",
    "RenderState",
    "UnitTorque",
    "calibration_sequence",
    "presence_channel",
    "presence_level_Nmm",
    "render_sequence",
    "render_torque",
    "smoothing_alpha",
    "smoothing_group_delay_s",
    "step",
    "with_presence",
]
