"""Identify each motor's drive (J, b, τ_c) from a free-motion log of motor angles and torques.

The drive model of :mod:`cathsense.estimation.drive`, τ_m = J·θ̈ + b·θ̇ + τ_c·sgn(θ̇) +
τ_load, is fitted per motor by least squares in its integrated (momentum) form, so the
positions are differentiated once, not twice: over windows [t_a, t_b] of ``window_s``,

    ∫(τ_m − τ_model) dt = J·(θ̇_b − θ̇_a) + b·(θ_b − θ_a) + τ_c·∫sgn(θ̇) dt + c·(t_b − t_a)

with τ_model = ρ·T_model(q)/(η·G) the free-space model's load (T_model of
:class:`cathsense.statics.QuasiStaticModel` at the logged q) and c an offset (a
pose-independent bias of the model or the torque reading, not taken for friction). The
model's load enters with its scale fixed at 1: a free scale is confounded with J for any
near-sinusoidal motion (J·θ̈ ∝ θ, like the elastic load) and with the offset for a cable
that always stays at the pretension minimum. Its pose-dependent error is left in the
residual, and so in the standard errors. θ̇ at the window ends is the central difference
of the positions. The torque readings are taken as the drive's mean since the previous
sample (:class:`cathsense.estimation.drive.ObserverConfig`), so Σ τ·Δt is ∫τ_m dt.
Windows in which the motor comes within ``stick_speed_rad_s`` of rest are left out (the
friction torque of a motor at rest is unknown, anywhere in ±τ_c).

Refusals (CalibrationError, naming the motor): too few moving windows; a regressor matrix
whose (column-scaled) condition number exceeds MAX_COND (no velocity or acceleration
variety, or motion in one direction only); a standard error above MAX_REL_STD of the value
(with an absolute floor, so a near-zero b or τ_c is accepted as known to be small).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cathsense.errors import CathsenseError
from cathsense.estimation.drive import DriveParams
from cathsense.robot import Robot
from cathsense.statics import QuasiStaticModel
from cathsense.util.types import FloatArray

MAX_COND = 1e4
MAX_REL_STD = 0.2
MIN_WINDOWS = 20
# absolute floors of the accepted standard errors (a 5 mm drum: 1e-5 N·m is 2 mN of tension)
STD_FLOOR = {"J": 2e-8, "b": 2e-6, "c": 2e-5}


class DriveFitError(CathsenseError, ValueError):
    """The sweep cannot identify the drive (calibration.CalibrationError wraps it)."""


@dataclass(frozen=True)
class DriveFit:
    """Identified drive parameters per motor, (N, 3) each, with standard errors; the fitted
    fit's residual rms as a mean torque over a window and the offset (N, 3), windows used per
    motor (N, 3), and the condition numbers."""

    inertia_kg_m2: FloatArray
    viscous_Nm_s_per_rad: FloatArray
    coulomb_Nm: FloatArray
    inertia_std: FloatArray
    viscous_std: FloatArray
    coulomb_std: FloatArray
    residual_Nm: FloatArray
    offset_Nm: FloatArray
    windows: NDArray[np.int64]
    cond: FloatArray

    def params(self) -> DriveParams:
        """The observer's parameters (:class:`cathsense.estimation.drive.DriveObserver`)."""
        return DriveParams.create(
            self.inertia_kg_m2.shape[0],
            np.maximum(self.inertia_kg_m2, 0.0),
            np.maximum(self.viscous_Nm_s_per_rad, 0.0),
            np.maximum(self.coulomb_Nm, 0.0),
            self.inertia_std,
            self.viscous_std,
            self.coulomb_std,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "inertia_kg_m2": self.inertia_kg_m2.tolist(),
            "viscous_Nm_s_per_rad": self.viscous_Nm_s_per_rad.tolist(),
            "coulomb_Nm": self.coulomb_Nm.tolist(),
            "inertia_std": self.inertia_std.tolist(),
            "viscous_std": self.viscous_std.tolist(),
            "coulomb_std": self.coulomb_std.tolist(),
            "residual_Nm": self.residual_Nm.tolist(),
            "offset_Nm": self.offset_Nm.tolist(),
            "windows": self.windows.tolist(),
            "cond": self.cond.tolist(),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], n_units: int) -> DriveFit:
        """Read :meth:`to_json`'s dict; raises ValueError naming the bad field."""
        out: dict[str, Any] = {}
        for key in (
            "inertia_kg_m2",
            "viscous_Nm_s_per_rad",
            "coulomb_Nm",
            "inertia_std",
            "viscous_std",
            "coulomb_std",
            "residual_Nm",
            "offset_Nm",
            "windows",
            "cond",
        ):
            try:
                v = np.asarray(d[key], dtype=float)
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"{key}: missing or malformed: {exc}") from None
            if v.shape != (n_units, 3) or not np.all(np.isfinite(v)):
                raise ValueError(f"{key}: expected {n_units}×3 finite values")
            out[key] = v
        out["windows"] = out["windows"].astype(np.int64)
        fit = cls(**out)
        fit.params()  # validates signs
        return fit


def _group_name(group: list[tuple[int, int]], n: int) -> str:
    if len(group) == 1:
        return f"unit {group[0][0] + 1} cable {group[0][1] + 1}"
    if len(group) == 3:
        return f"unit {group[0][0] + 1}"
    return "the motors"


def model_load_torque(robot: Robot, q: ArrayLike) -> FloatArray:
    """The free-space model's motor load torque (T, N, 3) at q (T, N, 2)."""
    model = QuasiStaticModel(robot)
    qa = np.asarray(q, dtype=float)
    T = np.stack([model.tensions(x) for x in qa])
    return np.asarray(robot.actuation.torque_from_tension(T), dtype=np.float64)


def _central_velocity(t: FloatArray, th: FloatArray) -> FloatArray:
    """θ̇ at every sample (T, ...): central differences, one-sided at the ends."""
    return np.asarray(np.gradient(th, t, axis=0), dtype=np.float64)


def fit_drive(
    robot: Robot,
    t_s: ArrayLike,
    motor_rad: ArrayLike,
    torque_Nm: ArrayLike,
    q: ArrayLike,
    window_s: float = 0.01,
    stick_speed_rad_s: float = 5e-3,
    pool: str = "motor",
) -> DriveFit:
    """Fit J, b, τ_c of every motor from a free sweep (see the module docstring).

    t_s (T,) increasing; motor_rad, torque_Nm (T, N, 3); q (T, N, 2) the joint variables
    read from them. pool: fit J, b, τ_c per "motor", per "unit" (its three motors share
    them) or for "all" motors at once (one drive type; each motor keeps its own offset).
    Raises DriveFitError when the sweep does not excite the drive.
    """
    t = np.asarray(t_s, dtype=float)
    th = np.asarray(motor_rad, dtype=float)
    tau = np.asarray(torque_Nm, dtype=float)
    n = robot.n_units
    if t.ndim != 1 or th.shape != (t.shape[0], n, 3) or tau.shape != th.shape:
        raise DriveFitError(
            f"drive fit: expected t (T,), motor angles and torques (T, {n}, 3), got "
            f"{t.shape}, {th.shape}, {tau.shape}"
        )
    if t.shape[0] < 3 or not np.all(np.diff(t) > 0):
        raise DriveFitError("drive fit: the log's times must increase strictly (≥ 3 samples)")
    load = model_load_torque(robot, q)
    omega = _central_velocity(t, th)
    dt = np.diff(t)
    wbar = np.diff(th, axis=0) / dt[:, None, None]  # mean velocity of each interval
    slow = np.abs(wbar) < stick_speed_rad_s
    sgn_int = np.sign(wbar) * dt[:, None, None]
    tau_int = tau[1:] * dt[:, None, None]  # each reading is its interval's mean
    load_int = 0.5 * (load[1:] + load[:-1]) * dt[:, None, None]
    # window edges on the sample grid
    edges = [0]
    for k in range(1, t.shape[0]):
        if t[k] - t[edges[-1]] >= window_s:
            edges.append(k)
    e = np.asarray(edges)
    if e.size < MIN_WINDOWS + 1:
        raise DriveFitError(
            f"free-motion sweep lasts {t[-1] - t[0]:.3g} s: fewer than {MIN_WINDOWS} windows of "
            f"{window_s:g} s, too short to identify the drives"
        )
    a, b = e[:-1], e[1:]

    def wsum(x: FloatArray) -> FloatArray:  # per-window sums of interval quantities
        c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
        return np.asarray(c[b] - c[a], dtype=np.float64)

    X_all = np.stack(
        [
            omega[b] - omega[a],
            th[b] - th[a],
            wsum(sgn_int),
            np.broadcast_to((t[b] - t[a])[:, None, None], (a.size, n, 3)),
        ],
        axis=-1,
    )  # (W, N, 3, 4)
    y_all = wsum(tau_int) - wsum(load_int)
    moving = wsum(slow.astype(float)) == 0  # (W, N, 3): no interval near rest
    shape = (n, 3)
    res = {k: np.zeros(shape) for k in ("J", "b", "c", "sJ", "sb", "sc", "rms", "off", "cond")}
    wins = np.zeros(shape, dtype=np.int64)
    for i in range(n):
        for j in range(3):
            wins[i, j] = int(moving[:, i, j].sum())
            if wins[i, j] < MIN_WINDOWS:
                raise DriveFitError(
                    f"free-motion sweep does not excite the drive of unit {i + 1} cable "
                    f"{j + 1}: only {wins[i, j]} windows of {window_s:g} s in motion (need "
                    f"{MIN_WINDOWS}); move every motor, without stops"
                )
    if pool == "motor":
        groups = [[(i, j)] for i in range(n) for j in range(3)]
    elif pool == "unit":
        groups = [[(i, j) for j in range(3)] for i in range(n)]
    elif pool == "all":
        groups = [[(i, j) for i in range(n) for j in range(3)]]
    else:
        raise ValueError(f"pool: expected 'motor', 'unit' or 'all', got {pool!r}")
    for group in groups:
        name = _group_name(group, n)
        m = len(group)
        # shared (J, b, τ_c), one offset per motor
        blocks, ys = [], []
        for g, (i, j) in enumerate(group):
            rows = moving[:, i, j]
            Xg = np.zeros((int(rows.sum()), 3 + m))
            Xg[:, :3] = X_all[rows, i, j, :3]
            Xg[:, 3 + g] = X_all[rows, i, j, 3]
            blocks.append(Xg)
            ys.append(y_all[rows, i, j])
        X, y = np.concatenate(blocks), np.concatenate(ys)
        scale = np.linalg.norm(X, axis=0)
        scale[scale == 0] = 1.0
        Xs = X / scale
        sv = np.linalg.svd(Xs, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
        if cond > MAX_COND:
            raise DriveFitError(
                f"free-motion sweep does not excite the drive of {name}: its regressors "
                f"(acceleration, velocity, direction, offset) are nearly dependent "
                f"(condition number {cond:.3g} > {MAX_COND:g}); accelerate and decelerate at "
                "different speeds, in both directions"
            )
        coef, *_ = np.linalg.lstsq(Xs, y, rcond=None)
        r = y - Xs @ coef
        cov = float(r @ r) / max(y.size - X.shape[1], 1) * np.linalg.inv(Xs.T @ Xs)
        p = coef / scale
        sd = np.sqrt(np.diag(cov)) / scale
        for key, k in (("J", 0), ("b", 1), ("c", 2)):
            limit = MAX_REL_STD * abs(p[k]) + STD_FLOOR[key]
            if sd[k] > limit:
                label = {"J": "inertia J", "b": "viscous friction b", "c": "Coulomb τ_c"}
                raise DriveFitError(
                    f"free-motion sweep does not excite the drive of {name} enough: "
                    f"{label[key]} = {p[k]:.3g} ± {sd[k]:.2g} (need ± {limit:.2g}); "
                    "sweep longer, faster or with more changes of speed"
                )
        rms = math.sqrt(float(r @ r) / y.size) / window_s
        for g, (i, j) in enumerate(group):
            for key, k in (("J", 0), ("b", 1), ("c", 2)):
                res[key][i, j], res["s" + key][i, j] = p[k], sd[k]
            res["off"][i, j] = p[3 + g]
            res["rms"][i, j] = rms
            res["cond"][i, j] = cond
    return DriveFit(
        res["J"], res["b"], res["c"], res["sJ"], res["sb"], res["sc"], res["rms"], res["off"],
        wins, res["cond"],
    )  # fmt: skip


__all__ = ["DriveFit", "DriveFitError", "fit_drive", "model_load_torque"]
