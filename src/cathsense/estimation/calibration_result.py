"""A fitted calibration: what it holds, how the estimator uses it, and its file.

:class:`Calibration` is what :func:`cathsense.estimation.calibration.fit_calibration`
returns and ``cathsense estimate --calibration`` / the runtime load: the residual
baseline's coefficients, the stiffness scale c_i, the identified cable friction
(:class:`FrictionFit`) and optionally the drive fit. ``baseline(robot)`` is the
estimator's ``calibrated`` baseline, M_model(q; c) + B·φ(q) with φ = :func:`features`.

File format (JSON, ``format: cathsense-calibration``): version 2 adds ``friction`` and
``stiffness_scale``, and optionally ``drive``; version 1 files (residual only) still load,
with no friction and unit scales. :func:`load_calibration` names the file and the field of
anything it cannot read.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cathsense.errors import CathsenseError
from cathsense.estimation.drive import DriveParams
from cathsense.estimation.drive_fit import DriveFit
from cathsense.estimation.friction import CapstanFriction, FrictionCompensation
from cathsense.kinematics import uv_from_q
from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel
from cathsense.util.types import FloatArray

FORMAT = "cathsense-calibration"
VERSION = 2
READABLE_VERSIONS = (1, 2)


class CalibrationError(CathsenseError, ValueError):
    """A calibration cannot be fitted or loaded; the message says why."""


def features(q: ArrayLike) -> FloatArray:
    """φ(q) = (1, u_1, v_1, …); q (..., N, 2) → (..., 2N + 1)."""
    uv = uv_from_q(q)
    flat = uv.reshape((*uv.shape[:-2], -1))
    return np.concatenate([np.ones((*flat.shape[:-1], 1)), flat], axis=-1)


@dataclass(frozen=True)
class FrictionFit:
    """Identified cable friction. mu ± mu_std; wrap convention (shaft_wrap_rad,
    own_fraction) of :func:`cathsense.estimation.friction.cable_wrap`; fit quality:
    reversals counted, samples left out as sticking, rms of the moment fit (N·m)."""

    mu: float
    mu_std: float
    shaft_wrap_rad: float = 0.0
    own_fraction: float = 1.0
    reversals: int = 0
    stick_samples: int = 0
    moment_rms_Nm: float = 0.0

    def compensation(self) -> FrictionCompensation:
        return FrictionCompensation(
            CapstanFriction(self.mu),
            shaft_wrap_rad=self.shaft_wrap_rad,
            own_fraction=self.own_fraction,
            mu_std=self.mu_std,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "mu": self.mu,
            "mu_std": self.mu_std,
            "shaft_wrap_rad": self.shaft_wrap_rad,
            "own_fraction": self.own_fraction,
            "reversals": self.reversals,
            "stick_samples": self.stick_samples,
            "moment_rms_Nm": self.moment_rms_Nm,
        }


@dataclass(frozen=True)
class Calibration:
    """coefficients: (N, 2, 2N + 1); rms_Nm: fit residual per unit (N,).

    stiffness_scale (N,): c_i applied to K_i (see the module doc for what it means),
    with its standard error; friction: the identified μ or None (not fitted, or a
    version-1 file).
    """

    robot_name: str
    coefficients: FloatArray
    rms_Nm: FloatArray
    samples: int
    stiffness_scale: FloatArray | None = None
    stiffness_scale_std: FloatArray | None = None
    friction: FrictionFit | None = None
    version: int = VERSION
    quality: dict[str, Any] = field(default_factory=dict)
    drive: DriveFit | None = None

    def drive_params(self) -> DriveParams | None:
        """The drive observer's parameters, or None without a drive fit."""
        return None if self.drive is None else self.drive.params()

    def corrected_robot(self, robot: Robot) -> Robot:
        """``robot`` with K_i scaled by stiffness_scale (E_i scaled; r_i kept)."""
        self._check_robot(robot)
        if self.stiffness_scale is None:
            return robot
        units = tuple(
            replace(u, youngs_modulus=u.youngs_modulus * float(c))
            for u, c in zip(robot.units, self.stiffness_scale, strict=True)
        )
        return replace(robot, units=units)

    def _check_robot(self, robot: Robot) -> None:
        if robot.n_units != self.coefficients.shape[0]:
            raise CalibrationError(
                f"calibration is for {self.coefficients.shape[0]} units, robot has {robot.n_units}"
            )

    def baseline(self, robot: Robot) -> Any:
        """A function q (N, 2) → baseline moments (N, 2) for the estimator."""
        model = QuasiStaticModel(self.corrected_robot(robot))
        B = self.coefficients

        def fn(q: FloatArray) -> FloatArray:
            return model.moments(q) + B @ features(q)

        return fn

    def friction_compensation(self) -> FrictionCompensation | None:
        """The estimator's ``friction=`` argument, or None without a friction fit."""
        return None if self.friction is None else self.friction.compensation()

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "robot": self.robot_name,
            "samples": self.samples,
            "rms_Nm": self.rms_Nm.tolist(),
            "coefficients": self.coefficients.tolist(),
        }
        n = self.coefficients.shape[0]
        scale = np.ones(n) if self.stiffness_scale is None else self.stiffness_scale
        std = np.zeros(n) if self.stiffness_scale_std is None else self.stiffness_scale_std
        out["stiffness_scale"] = scale.tolist()
        out["stiffness_scale_std"] = std.tolist()
        out["friction"] = None if self.friction is None else self.friction.to_json()
        out["drive"] = None if self.drive is None else self.drive.to_json()
        out["quality"] = self.quality
        return out

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=2), encoding="utf-8")


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file (versions 1 and 2); errors name the file and the field."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read calibration: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"{p}: format: not a {FORMAT} file")
    version = data.get("version")
    if version not in READABLE_VERSIONS:
        raise CalibrationError(
            f"{p}: version: {version!r} not readable (this build reads {READABLE_VERSIONS})"
        )
    try:
        B = np.asarray(data["coefficients"], dtype=float)
        rms = np.asarray(data["rms_Nm"], dtype=float)
        robot_name, samples = str(data["robot"]), int(data["samples"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{p}: malformed calibration field: {exc}") from None
    if B.ndim != 3 or B.shape[1] != 2 or B.shape[2] != 2 * B.shape[0] + 1:
        raise CalibrationError(f"{p}: coefficients: expected shape (N, 2, 2N+1), got {B.shape}")
    if not np.all(np.isfinite(B)):
        raise CalibrationError(f"{p}: coefficients: non-finite values")
    if version == 1:
        return Calibration(robot_name, B, rms, samples, version=1)
    n = B.shape[0]
    scale = _vector(p, data, "stiffness_scale", n, positive=True)
    scale_std = _vector(p, data, "stiffness_scale_std", n, positive=False)
    fr = None
    if data.get("friction") is not None:
        f = data["friction"]
        try:
            fr = FrictionFit(
                float(f["mu"]),
                float(f["mu_std"]),
                float(f.get("shaft_wrap_rad", 0.0)),
                float(f.get("own_fraction", 1.0)),
                int(f.get("reversals", 0)),
                int(f.get("stick_samples", 0)),
                float(f.get("moment_rms_Nm", 0.0)),
            )
            fr.compensation()  # validates the values
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{p}: friction: malformed: {exc}") from None
    q_raw = data.get("quality")
    quality: dict[str, Any] = q_raw if isinstance(q_raw, dict) else {}
    drive = None
    if data.get("drive") is not None:
        try:
            drive = DriveFit.from_json(data["drive"], n)
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"{p}: drive: {exc}") from None
    return Calibration(robot_name, B, rms, samples, scale, scale_std, fr, 2, quality, drive)


def _vector(p: Path, data: dict[str, Any], key: str, n: int, positive: bool) -> FloatArray:
    try:
        v = np.asarray(data[key], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{p}: {key}: missing or malformed: {exc}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v <= 0 if positive else v < 0):
        raise CalibrationError(
            f"{p}: {key}: expected {n} finite {'positive ' if positive else ''}values"
        )
    return v
