"""The `calibrated` baseline: a residual model fitted from recorded free motion.

The quasi-static model's free-space moments are corrected by a linear model in
the singularity-free joint variables: M_k(q) ≈ M_model,k(q) + B_k·φ(q), with
φ(q) = (1, u_1, v_1, …, u_N, v_N). That absorbs stiffness and hole-radius
errors to first order, and a constant offset (sensor bias). The later friction
issue extends the calibration; the file format carries a version for that.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cathsense.kinematics import uv_from_q
from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel, driving_moments

FloatArray = NDArray[np.float64]
FORMAT = "cathsense-calibration"
VERSION = 1


class CalibrationError(ValueError):
    """A calibration cannot be fitted or loaded; the message says why."""


def features(q: ArrayLike) -> FloatArray:
    """φ(q) = (1, u_1, v_1, …); q (..., N, 2) → (..., 2N + 1)."""
    uv = uv_from_q(q)
    flat = uv.reshape((*uv.shape[:-2], -1))
    return np.concatenate([np.ones((*flat.shape[:-1], 1)), flat], axis=-1)


@dataclass(frozen=True)
class Calibration:
    """coefficients: (N, 2, 2N + 1); rms_Nm: fit residual per unit (N,)."""

    robot_name: str
    coefficients: FloatArray
    rms_Nm: FloatArray
    samples: int

    def baseline(self, robot: Robot) -> Any:
        """A function q (N, 2) → baseline moments (N, 2) for the estimator."""
        if robot.n_units != self.coefficients.shape[0]:
            raise CalibrationError(
                f"calibration is for {self.coefficients.shape[0]} units, robot has {robot.n_units}"
            )
        model = QuasiStaticModel(robot)
        B = self.coefficients

        def fn(q: FloatArray) -> FloatArray:
            return model.moments(q) + B @ features(q)

        return fn

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "robot": self.robot_name,
            "samples": self.samples,
            "rms_Nm": self.rms_Nm.tolist(),
            "coefficients": self.coefficients.tolist(),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=2), encoding="utf-8")


def fit_calibration(robot: Robot, q: ArrayLike, tensions: ArrayLike) -> Calibration:
    """Fit the residual model from free motion: q (T, N, 2), tensions (T, N, 3)."""
    qa = np.asarray(q, dtype=float)
    T = np.asarray(tensions, dtype=float)
    n_f = 2 * robot.n_units + 1
    if qa.ndim != 3 or qa.shape[0] < 3 * n_f:
        raise CalibrationError(
            f"free-motion sweep has {qa.shape[0] if qa.ndim == 3 else 0} samples; "
            f"need at least {3 * n_f} for {n_f} parameters per unit"
        )
    Phi = features(qa)  # (T, F)
    s = np.linalg.svd(Phi[:, 1:] - Phi[:, 1:].mean(axis=0), compute_uv=False)
    if s[-1] < 1e-6 * max(s[0], 1e-300) or s[0] == 0:
        raise CalibrationError(
            "free-motion sweep does not excite every joint direction (u_i and v_i of "
            "every unit must vary independently): move every unit in two planes"
        )
    model = QuasiStaticModel(robot)
    resid = driving_moments(robot, T) - np.stack([model.moments(qk) for qk in qa])
    Y = resid.reshape(qa.shape[0], -1)  # (T, 2N)
    coef, *_ = np.linalg.lstsq(Phi, Y, rcond=None)  # (F, 2N)
    fit = Phi @ coef - Y
    rms = np.sqrt(np.mean(fit.reshape(qa.shape[0], robot.n_units, 2) ** 2, axis=(0, 2)))
    B = np.asarray(coef.T.reshape(robot.n_units, 2, n_f), dtype=np.float64)
    return Calibration(robot.name, B, rms, int(qa.shape[0]))


def load_calibration(path: str | Path) -> Calibration:
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read calibration: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"{p}: format: not a {FORMAT} file")
    try:
        B = np.asarray(data["coefficients"], dtype=float)
        rms = np.asarray(data["rms_Nm"], dtype=float)
        out = Calibration(str(data["robot"]), B, rms, int(data["samples"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{p}: malformed calibration field: {exc}") from None
    if B.ndim != 3 or B.shape[1] != 2 or B.shape[2] != 2 * B.shape[0] + 1:
        raise CalibrationError(f"{p}: coefficients: expected shape (N, 2, 2N+1), got {B.shape}")
    if not np.all(np.isfinite(B)):
        raise CalibrationError(f"{p}: coefficients: non-finite values")
    return out
