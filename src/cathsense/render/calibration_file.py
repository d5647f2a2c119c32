"""Per-subject calibration profiles (TOML): thresholds and gains per motor.

Format (every key optional except ``subject``; motors not listed keep the defaults
threshold_Nmm = 5, gain = 1)::

    subject = "S01"
    actuator = "LRA"            # ERM | LRA | voice-coil
    k_Hz_per_Nmm = 4.0          # the article's k
    saturation_Nmm = 100.0

    [motors.palm_centre]
    threshold_Nmm = 4.0
    gain = 0.8

Errors name the file, the line and the field:
``s01.toml:7: motors.thumb_root.gain: must lie in (0, 10] (got -1.0)``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cathsense.errors import CathsenseError
from cathsense.render.actuators import PROFILES, get_profile
from cathsense.render.layout import MOTOR_NAMES
from cathsense.render.vibrotactile import Calibration, MotorCalibration, RenderSettings

# Reuse the robot loader's TOML line scanner rather than a second copy of it.
from cathsense.util.toml_lines import line_index as _line_index

TOP_KEYS = ("subject", "actuator", "k_Hz_per_Nmm", "saturation_Nmm", "motors")
MOTOR_KEYS = ("threshold_Nmm", "gain")
DEFAULT_SATURATION_NMM = 100.0


class CalibrationFileError(CathsenseError, ValueError):
    """A calibration profile is malformed; the message names file, line and field."""


@dataclass(frozen=True)
class CalibrationFile:
    """A parsed profile: the calibration plus optional renderer overrides."""

    calibration: Calibration
    actuator: str | None = None
    k_Hz_per_Nmm: float | None = None
    saturation_Nmm: float | None = None
    source: str = "<string>"

    def settings(self, profile: str | None = None) -> RenderSettings:
        """RenderSettings for this subject (``profile`` overrides the file's actuator)."""
        name = profile or self.actuator or "voice-coil"
        kw: dict[str, Any] = {"profile": get_profile(name), "calibration": self.calibration}
        if self.k_Hz_per_Nmm is not None:
            kw["k_Hz_per_Nmm"] = self.k_Hz_per_Nmm
        if self.saturation_Nmm is not None:
            kw["saturation_Nmm"] = self.saturation_Nmm
        try:
            return RenderSettings(**kw)
        except ValueError as exc:
            raise CalibrationFileError(f"{self.source}: {exc}") from None


def _number(fail: Any, path: tuple[str, ...], v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise fail(path, f"must be a number (got {type(v).__name__})")
    x = float(v)
    if not math.isfinite(x):
        raise fail(path, f"must be finite (got {x})")
    return x


def parse_calibration(text: str, source: str = "<string>") -> CalibrationFile:
    """Parse and validate a calibration profile from TOML ``text``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationFileError(f"{source}: invalid TOML: {exc}") from None
    lines = _line_index(text)

    def fail(path: tuple[str, ...], message: str) -> CalibrationFileError:
        keys = [(".".join(path[:-1]), path[-1]), (".".join(path),), (path[0],)]
        line = next((lines[k] for k in keys if k in lines), None)
        where = f"{source}:{line}" if line is not None else source
        return CalibrationFileError(f"{where}: {'.'.join(path)}: {message}")

    for key in data:
        if key not in TOP_KEYS:
            raise fail((key,), f"unknown key (known: {', '.join(TOP_KEYS)})")
    if "subject" not in data:
        raise CalibrationFileError(f"{source}: subject: required field missing")
    subject = data["subject"]
    if not isinstance(subject, str) or not subject:
        raise fail(("subject",), "must be a non-empty string")
    actuator = data.get("actuator")
    if actuator is not None:
        if not isinstance(actuator, str):
            raise fail(("actuator",), "must be a string")
        try:
            actuator = get_profile(actuator).name
        except ValueError:
            raise fail(
                ("actuator",), f"unknown actuator {actuator!r} (known: {', '.join(PROFILES)})"
            ) from None
    k = None
    if "k_Hz_per_Nmm" in data:
        k = _number(fail, ("k_Hz_per_Nmm",), data["k_Hz_per_Nmm"])
        if k <= 0:
            raise fail(("k_Hz_per_Nmm",), f"must be > 0 (got {k})")
    sat = None
    if "saturation_Nmm" in data:
        sat = _number(fail, ("saturation_Nmm",), data["saturation_Nmm"])
        if sat <= 0:
            raise fail(("saturation_Nmm",), f"must be > 0 (got {sat})")
    motors_tbl = data.get("motors", {})
    if not isinstance(motors_tbl, dict):
        raise fail(("motors",), "must be a table of motor tables")
    for name in motors_tbl:
        if name not in MOTOR_NAMES:
            raise fail(("motors", name), f"unknown motor (known: {', '.join(MOTOR_NAMES)})")
    motors: list[MotorCalibration] = []
    limit = sat if sat is not None else DEFAULT_SATURATION_NMM
    for name in MOTOR_NAMES:
        tbl = motors_tbl.get(name, {})
        if not isinstance(tbl, dict):
            raise fail(("motors", name), "must be a table")
        for key in tbl:
            if key not in MOTOR_KEYS:
                raise fail(("motors", name, key), f"unknown key (known: {', '.join(MOTOR_KEYS)})")
        thr = 5.0
        gain = 1.0
        if "threshold_Nmm" in tbl:
            thr = _number(fail, ("motors", name, "threshold_Nmm"), tbl["threshold_Nmm"])
            if not 0 <= thr < limit:
                raise fail(
                    ("motors", name, "threshold_Nmm"),
                    f"must lie in [0, saturation_Nmm = {limit}) (got {thr})",
                )
        if "gain" in tbl:
            gain = _number(fail, ("motors", name, "gain"), tbl["gain"])
            if not 0 < gain <= 10:
                raise fail(("motors", name, "gain"), f"must lie in (0, 10] (got {gain})")
        motors.append(MotorCalibration(threshold_Nmm=thr, gain=gain))
    return CalibrationFile(
        calibration=Calibration(motors=tuple(motors), subject=subject),
        actuator=actuator,
        k_Hz_per_Nmm=k,
        saturation_Nmm=sat,
        source=source,
    )


def load_calibration(path: str | Path) -> CalibrationFile:
    """Read a calibration profile file (errors name the file)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationFileError(
            f"{p}: cannot read calibration profile: {exc.strerror}"
        ) from None
    return parse_calibration(text, source=str(p))


def calibration_to_toml(cal: Calibration, actuator: str | None = None) -> str:
    """Write a calibration back as TOML (round-trips through :func:`parse_calibration`)."""
    out = [f"subject = {cal.subject!r}".replace("'", '"')]
    if actuator is not None:
        out.append(f'actuator = "{actuator}"')
    for name, mc in zip(MOTOR_NAMES, cal.motors, strict=True):
        out += [
            "",
            f"[motors.{name}]",
            f"threshold_Nmm = {mc.threshold_Nmm!r}",
            f"gain = {mc.gain!r}",
        ]
    return "\n".join(out) + "\n"
