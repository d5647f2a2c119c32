"""Actuator profiles: what a tactor can render and how fast.

An ERM's frequency follows its drive voltage and an LRA only vibrates near its
resonance, so both code torque in *amplitude*; a wideband voice-coil tactor can
take the article's frequency code f = k·|M| (PHYSICS.md §5) within its band, or
frequency and amplitude together ("both"). Figures are typical datasheet values
(coin ERM ~ 200 Hz at rated voltage and ~ 40 ms to spin up; a 175 Hz LRA on a
DRV2605L in real-time-playback mode, 7-bit, ~ 15 ms with overdrive; voice-coil
tactors 40–400 Hz, ~ 2 ms), to be replaced by measured ones per glove.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Coding = Literal["frequency", "amplitude", "both"]
CODINGS: tuple[str, ...] = ("frequency", "amplitude", "both")


@dataclass(frozen=True)
class ActuatorProfile:
    """One actuator type.

    coding: default coding mode; frequency_settable: whether the drive can set frequency
    independently (only then are "frequency" and "both" allowed); band_Hz: (f_min, f_max)
    rendered band; nominal_frequency_Hz: the frequency an amplitude-coded actuator runs
    at (for an ERM at full drive: its frequency scales with amplitude,
    ``frequency_tracks_amplitude``); latency_s: time to reach amplitude;
    amplitude_levels: drive resolution (2**bits); amplitude_min: smallest drive that
    still vibrates (ERM start voltage), applied to every motor that is on.
    """

    name: str
    coding: Coding
    frequency_settable: bool
    band_Hz: tuple[float, float]
    nominal_frequency_Hz: float
    frequency_tracks_amplitude: bool
    latency_s: float
    amplitude_levels: int
    amplitude_min: float

    def __post_init__(self) -> None:
        lo, hi = self.band_Hz
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"{self.name}: band_Hz: need 0 < f_min <= f_max (got {self.band_Hz})")
        if self.coding not in CODINGS:
            raise ValueError(f"{self.name}: coding: must be one of {CODINGS} (got {self.coding!r})")
        if self.coding != "amplitude" and not self.frequency_settable:
            raise ValueError(f"{self.name}: coding: {self.coding!r} needs a settable frequency")
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0):
            raise ValueError(f"{self.name}: latency_s: must be finite and >= 0")
        if self.amplitude_levels < 2:
            raise ValueError(f"{self.name}: amplitude_levels: must be >= 2")
        if not 0.0 <= self.amplitude_min < 1.0:
            raise ValueError(f"{self.name}: amplitude_min: must lie in [0, 1)")
        if not (math.isfinite(self.nominal_frequency_Hz) and self.nominal_frequency_Hz > 0):
            raise ValueError(f"{self.name}: nominal_frequency_Hz: must be finite and > 0")


PROFILES: dict[str, ActuatorProfile] = {
    "ERM": ActuatorProfile(
        name="ERM",
        coding="amplitude",
        frequency_settable=False,
        band_Hz=(50.0, 200.0),
        nominal_frequency_Hz=200.0,
        frequency_tracks_amplitude=True,
        latency_s=0.040,
        amplitude_levels=256,
        amplitude_min=0.25,
    ),
    "LRA": ActuatorProfile(
        name="LRA",
        coding="amplitude",
        frequency_settable=False,
        band_Hz=(170.0, 180.0),
        nominal_frequency_Hz=175.0,
        frequency_tracks_amplitude=False,
        latency_s=0.015,
        amplitude_levels=128,
        amplitude_min=0.10,
    ),
    "voice-coil": ActuatorProfile(
        name="voice-coil",
        coding="frequency",
        frequency_settable=True,
        band_Hz=(40.0, 400.0),
        nominal_frequency_Hz=250.0,
        frequency_tracks_amplitude=False,
        latency_s=0.002,
        amplitude_levels=256,
        amplitude_min=0.0,
    ),
}


def quantise_amplitude(a: float, levels: int) -> float:
    """Amplitude ``a`` (0–1) on an actuator's ``levels``-step scale, never 0 while on."""
    q = round(a * (levels - 1))
    return max(q, 1) / (levels - 1)


def get_profile(name: str) -> ActuatorProfile:
    """Built-in profile by name (case-insensitive): ERM, LRA or voice-coil."""
    for key, prof in PROFILES.items():
        if key.lower() == name.lower():
            return prof
    raise ValueError(f"profile: unknown actuator profile {name!r} (known: {', '.join(PROFILES)})")
