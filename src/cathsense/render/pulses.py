"""The glove's calibration routine: each motor pulsed in turn, at chosen amplitudes.

A per-subject threshold staircase (``cathsense glove calibrate``, the pulse test) sends
these :class:`Pulse` steps; every other motor is off during a pulse and the whole glove
between pulses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from cathsense.render.actuators import ActuatorProfile, quantise_amplitude
from cathsense.render.commands import GloveCommand
from cathsense.render.layout import N_MOTORS


@dataclass(frozen=True)
class Pulse:
    """One step of the calibration routine: at ``start_s`` send ``command`` (then off)."""

    start_s: float
    duration_s: float
    channel: int
    level: float
    command: GloveCommand


def calibration_sequence(
    profile: ActuatorProfile,
    pulse_s: float = 0.3,
    gap_s: float = 0.2,
    levels: Sequence[float] = (1.0,),
    channels: Sequence[int] = tuple(range(N_MOTORS)),
) -> tuple[Pulse, ...]:
    """Pulse each motor in turn at each amplitude of ``levels`` (a staircase for thresholds).

    Pulses run at the profile's nominal frequency; all other motors are off. Between
    pulses the glove is all-off for ``gap_s``.
    """
    if not (math.isfinite(pulse_s) and pulse_s >= max(profile.latency_s, 1e-3)):
        raise ValueError(f"pulse_s: must be >= the actuator latency {profile.latency_s} s")
    if not (math.isfinite(gap_s) and gap_s >= 0):
        raise ValueError("gap_s: must be finite and >= 0")
    out: list[Pulse] = []
    t = 0.0
    for ch in channels:
        if not 0 <= ch < N_MOTORS:
            raise ValueError(f"channels: {ch} is not a channel 0..{N_MOTORS - 1}")
        for level in levels:
            if not (math.isfinite(level) and 0 < level <= 1):
                raise ValueError(f"levels: {level} must lie in (0, 1]")
            a = quantise_amplitude(max(profile.amplitude_min, level), profile.amplitude_levels)
            f = profile.nominal_frequency_Hz * a if profile.frequency_tracks_amplitude else None
            freq = [0.0] * N_MOTORS
            amp = [0.0] * N_MOTORS
            lo, hi = profile.band_Hz
            freq[ch] = min(hi, max(lo, f if f is not None else profile.nominal_frequency_Hz))
            amp[ch] = a
            out.append(Pulse(t, pulse_s, ch, a, GloveCommand(tuple(freq), tuple(amp))))
            t += pulse_s + gap_s
    return tuple(out)
