"""The sweep file: a TOML description of a Monte Carlo robustness sweep, validated.

Only ``robot`` and ``cases`` are required; every other key has the default listed in
:data:`DEFAULTS` (documented in docs/sweep.md). A distribution is either a bare number
(a constant) or an inline table::

    {dist = "uniform", low = a, high = b}
    {dist = "normal", mean = m, std = s}        # clipped to the field's valid range
    {dist = "loguniform", low = a, high = b}    # a, b > 0
    {dist = "choice", values = [v1, v2, ...]}

Errors name the file, line and dotted field, like the robot loader.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.robot import Robot, load_robot
from cathsense.util.toml_lines import TomlContext, read_text

DistKind = Literal["constant", "uniform", "normal", "loguniform", "choice"]


class SweepFileError(CathsenseError, ValueError):
    """A sweep file that cannot be used; the message names file:line: field."""


@dataclass(frozen=True)
class Dist:
    """One sampled quantity. ``lo``/``hi`` is the field's valid range (clipping bounds)."""

    kind: DistKind
    a: float = 0.0  # constant value, low, or mean
    b: float = 0.0  # high or std
    values: tuple[float, ...] = ()
    lo: float = -math.inf
    hi: float = math.inf

    def sample(self, rng: np.random.Generator, size: int | None = None) -> Any:
        """Draw ``size`` values (or a scalar when size is None)."""
        if self.kind == "constant":
            out = np.full(size or 1, self.a)
        elif self.kind == "uniform":
            out = rng.uniform(self.a, self.b, size or 1)
        elif self.kind == "loguniform":
            out = np.exp(rng.uniform(math.log(self.a), math.log(self.b), size or 1))
        elif self.kind == "normal":
            out = rng.normal(self.a, self.b, size or 1)
        else:
            out = np.asarray(self.values)[rng.integers(len(self.values), size=size or 1)]
        out = np.clip(np.asarray(out, dtype=float), self.lo, self.hi)
        return float(out[0]) if size is None else out

    def rms(self) -> float:
        """√E[x²] of the distribution (before clipping): the size of an error it describes."""
        a, b = self.a, self.b
        if self.kind == "constant":
            return abs(a)
        if self.kind == "uniform":
            return math.sqrt(((a + b) / 2) ** 2 + (b - a) ** 2 / 12)
        if self.kind == "normal":
            return math.sqrt(a * a + b * b)
        if self.kind == "loguniform":
            return math.sqrt((b * b - a * a) / (2 * math.log(b / a))) if b > a else a
        return math.sqrt(float(np.mean(np.square(self.values))))

    def describe(self) -> str:
        if self.kind == "constant":
            return f"{self.a:g}"
        if self.kind == "choice":
            return "choice " + ", ".join(f"{v:g}" for v in self.values)
        if self.kind == "normal":
            return f"normal(mean {self.a:g}, std {self.b:g})"
        return f"{self.kind}({self.a:g}, {self.b:g})"


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (SI inside; the file's units are in its key names)."""

    robot: Robot
    robot_ref: str
    cases: int
    seed: int
    tension_noise_N: Dist
    youngs_modulus_rel: Dist
    hole_radius_rel: Dist
    length_rel: Dist
    friction_mu: Dist
    contact_kind: Literal["force", "moment"]
    contact_unit: Dist  # 1-based
    contact_sigma: Dist
    contact_torque_Nmm: Dist
    contact_angle_deg: Dist
    alpha_deg: Dist
    beta_deg: Dist
    estimator_noise_N: float
    estimator_false_alarm: float
    estimator_baseline: Literal["model", "tare", "calibrated"]
    estimator_observation: Literal["cc", "cosserat", "rod"]
    reference_hold: Literal["cables", "end-disk"]
    chunk: int
    estimator_uncertainty: Literal["auto", "none", "prior", "residual"] = "auto"
    estimator_test: Literal["estimator", "cumulative"] = "estimator"
    estimator_stick_policy: Literal["unit", "cable"] = "cable"
    contact_free_fraction: float = 0.2
    contact_hold_ms: int = 20
    contact_approach_deg: float = 30.0
    contact_approach_samples: int = 5
    calibration_duration_s: float = 60.0
    calibration_rate_Hz: float = 2.0
    calibration_legs: int = 4
    calibration_beta_deg: tuple[float, float] = (5.0, 50.0)
    calibration_validation_s: float = 30.0
    cases_per_robot: int = 20
    source: str = field(default="<string>", compare=False)
    text: str = field(default="", compare=False, repr=False)


# Defaults of every optional key: (table, key) -> value as written in a file.
DEFAULTS: dict[tuple[str, str], Any] = {
    ("", "seed"): 0,
    ("noise", "tension_N"): {"dist": "uniform", "low": 0.0, "high": 0.1},
    ("model_error", "youngs_modulus_rel"): {"dist": "uniform", "low": -0.1, "high": 0.1},
    ("model_error", "hole_radius_rel"): {"dist": "uniform", "low": -0.02, "high": 0.02},
    ("model_error", "length_rel"): {"dist": "uniform", "low": -0.02, "high": 0.02},
    ("friction", "mu"): 0.0,
    ("contact", "kind"): "force",
    ("contact", "unit"): None,  # choice over all units
    ("contact", "sigma"): {"dist": "uniform", "low": 0.3, "high": 1.0},
    ("contact", "torque_Nmm"): {"dist": "uniform", "low": 5.0, "high": 60.0},
    ("contact", "angle_deg"): {"dist": "uniform", "low": -180.0, "high": 180.0},
    ("joints", "alpha_deg"): {"dist": "uniform", "low": -180.0, "high": 180.0},
    ("joints", "beta_deg"): {"dist": "uniform", "low": 0.0, "high": 50.0},
    ("estimator", "tension_noise_N"): 0.05,
    ("estimator", "false_alarm"): 1e-7,
    ("estimator", "baseline"): "model",
    ("estimator", "observation"): "rod",
    ("estimator", "uncertainty"): "auto",
    ("estimator", "test"): "estimator",
    ("estimator", "stick_policy"): "cable",
    ("contact", "free_fraction"): 0.2,
    ("contact", "hold_ms"): 20,
    ("contact", "approach_deg"): 30.0,
    ("contact", "approach_samples"): 5,
    ("calibration", "duration_s"): 60.0,
    ("calibration", "rate_Hz"): 2.0,
    ("calibration", "legs"): 4,
    ("calibration", "beta_min_deg"): 5.0,
    ("calibration", "beta_max_deg"): 50.0,
    ("calibration", "validation_s"): 30.0,
    ("reference", "hold"): "cables",
    ("run", "chunk"): 100,
    ("run", "cases_per_robot"): 20,
}
# Valid ranges of sampled fields (a distribution is clipped to them; uniform/choice bounds
# outside them are errors).
RANGES: dict[tuple[str, str], tuple[float, float]] = {
    ("noise", "tension_N"): (0.0, math.inf),
    ("model_error", "youngs_modulus_rel"): (-0.9, 10.0),
    ("model_error", "hole_radius_rel"): (-0.5, 0.5),
    ("model_error", "length_rel"): (-0.5, 0.5),
    ("friction", "mu"): (0.0, 2.0),
    ("contact", "sigma"): (0.05, 1.0),
    ("contact", "torque_Nmm"): (0.0, math.inf),
    ("contact", "angle_deg"): (-math.inf, math.inf),
    ("joints", "alpha_deg"): (-math.inf, math.inf),
    ("joints", "beta_deg"): (0.0, math.inf),  # the upper bound is the robot's beta_max
}
TABLES = {
    "noise",
    "model_error",
    "friction",
    "contact",
    "joints",
    "estimator",
    "reference",
    "run",
    "calibration",
}
BASELINES = ("model", "tare", "calibrated")
# the model uncertainty the χ² test adds (cathsense.estimation.uncertainty): "prior" the
# description's tolerances ([model_error]), "residual" the calibration's residual; "auto":
# prior for the model baseline, residual for the calibrated one, none for a tare
UNCERTAINTIES = ("auto", "none", "prior", "residual")
OBSERVATIONS = ("cc", "cosserat", "rod")
# a cable stuck in its holes (cathsense.estimation.friction): "cable" reads only that cable
# uncompensated, its stick interval as ΔM noise along its own direction; "unit" the whole unit
STICK_POLICIES = ("unit", "cable")
# what the reference simulator holds: the cable lengths (as a position-controlled robot
# does, cathsense.reproduce.holds) or each end disk's axis (its own ``joints`` hold)
HOLDS = ("cables", "end-disk")
TOP_KEYS = {"robot", "cases", "seed", *TABLES}
MAX_CASES = 100_000_000


_Ctx = TomlContext[SweepFileError]


def _dist(ctx: _Ctx, path: tuple[str, ...], value: Any, lo: float, hi: float) -> Dist:
    """Validate one distribution; bounds of uniform/choice/constant must lie in [lo, hi]."""

    def inside(v: float, what: tuple[str, ...]) -> float:
        if not lo <= v <= hi:
            raise ctx.fail(what, f"{v:g} outside the valid range [{lo:g}, {hi:g}]")
        return v

    if not isinstance(value, dict):
        return Dist("constant", inside(ctx.number(path, value), path), lo=lo, hi=hi)
    kind = value.get("dist")
    keys = {
        "uniform": {"low", "high"},
        "loguniform": {"low", "high"},
        "normal": {"mean", "std"},
        "choice": {"values"},
    }
    if kind not in keys:
        raise ctx.fail((*path, "dist"), f"expected one of {', '.join(keys)}, got {kind!r}")
    for k in value:
        if k != "dist" and k not in keys[kind]:
            raise ctx.fail((*path, k), f"unknown key for {kind} (allowed: {sorted(keys[kind])})")
    for k in keys[kind]:
        if k not in value:
            raise ctx.fail(path, f"{kind} needs '{k}'")
    if kind == "choice":
        vals = value["values"]
        if not isinstance(vals, list) or not vals:
            raise ctx.fail((*path, "values"), "expected a non-empty list of numbers")
        nums = tuple(inside(ctx.number((*path, "values"), v), (*path, "values")) for v in vals)
        return Dist("choice", values=nums, lo=lo, hi=hi)
    if kind == "normal":
        mean = ctx.number((*path, "mean"), value["mean"])
        std = ctx.number((*path, "std"), value["std"])
        if std < 0:
            raise ctx.fail((*path, "std"), f"must be >= 0 (got {std:g})")
        return Dist("normal", mean, std, lo=lo, hi=hi)
    low = inside(ctx.number((*path, "low"), value["low"]), (*path, "low"))
    high = inside(ctx.number((*path, "high"), value["high"]), (*path, "high"))
    if high < low:
        raise ctx.fail((*path, "high"), f"must be >= low ({low:g}), got {high:g}")
    if kind == "loguniform" and low <= 0:
        raise ctx.fail((*path, "low"), f"loguniform needs low > 0 (got {low:g})")
    return Dist(kind, low, high, lo=lo, hi=hi)


def _choice_str(ctx: _Ctx, path: tuple[str, ...], value: Any, allowed: tuple[str, ...]) -> Any:
    if value not in allowed:
        raise ctx.fail(path, f"expected one of {', '.join(allowed)}, got {value!r}")
    return value


def _int(ctx: _Ctx, path: tuple[str, ...], value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ctx.fail(path, f"expected an integer in [{lo}, {hi}], got {value!r}")
    return value


def _num(ctx: _Ctx, path: tuple[str, ...], value: Any, lo: float, hi: float) -> float:
    v = ctx.number(path, value)
    if not lo <= v <= hi:
        raise ctx.fail(path, f"{v:g} outside the valid range [{lo:g}, {hi:g}]")
    return v


def parse_sweep(text: str, source: str = "<string>", base_dir: Path | None = None) -> SweepSpec:
    """Parse and validate sweep TOML ``text``. A relative robot path is taken from base_dir."""
    ctx = _Ctx(source, text, SweepFileError)
    data = ctx.parse()
    for key, val in data.items():
        if key not in TOP_KEYS:
            raise ctx.fail((key,), f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})")
        if key in TABLES and not isinstance(val, dict):
            raise ctx.fail((key,), f"expected a table, got {type(val).__name__}")
    for key in ("robot", "cases"):
        ctx.require((key,), data, [key])
    robot_ref = data["robot"]
    if not isinstance(robot_ref, str) or not robot_ref:
        raise ctx.fail(("robot",), f"expected a robot name or path, got {robot_ref!r}")
    ref = robot_ref
    if base_dir is not None and (base_dir / robot_ref).is_file():
        ref = str(base_dir / robot_ref)
    try:
        robot = load_robot(ref)
    except ValueError as exc:
        raise ctx.fail(("robot",), str(exc)) from None
    cases = data["cases"]
    if isinstance(cases, bool) or not isinstance(cases, int) or not 1 <= cases <= MAX_CASES:
        raise ctx.fail(("cases",), f"expected an integer in [1, {MAX_CASES}], got {cases!r}")
    for table in TABLES:
        for key in data.get(table, {}):
            if (table, key) not in DEFAULTS:
                allowed = sorted(k for t, k in DEFAULTS if t == table)
                raise ctx.fail((table, key), f"unknown key (allowed: {', '.join(allowed)})")

    def get(table: str, key: str) -> Any:
        src = data if table == "" else data.get(table, {})
        return src.get(key, DEFAULTS[(table, key)])

    def dist(table: str, key: str, hi: float | None = None) -> Dist:
        lo, hi0 = RANGES[(table, key)]
        return _dist(ctx, (table, key), get(table, key), lo, hi0 if hi is None else hi)

    seed = get("", "seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ctx.fail(("seed",), f"expected a non-negative integer, got {seed!r}")
    n = robot.n_units
    unit_raw = get("contact", "unit")
    if unit_raw is None:
        unit = Dist("choice", values=tuple(float(i) for i in range(1, n + 1)), lo=1, hi=n)
    else:
        unit = _dist(ctx, ("contact", "unit"), unit_raw, 1, n)
        if unit.kind not in ("constant", "choice") or any(
            v != int(v) for v in (unit.values or (unit.a,))
        ):
            raise ctx.fail(("contact", "unit"), "expected a unit number (1-based) or a choice")
    beta_hi = math.degrees(float(robot.beta_max.min()))
    noise = get("estimator", "tension_noise_N")
    est_noise = ctx.number(("estimator", "tension_noise_N"), noise)
    if est_noise <= 0:
        raise ctx.fail(("estimator", "tension_noise_N"), f"must be > 0 (got {est_noise:g})")
    fa = ctx.number(("estimator", "false_alarm"), get("estimator", "false_alarm"))
    if not 0 < fa < 1:
        raise ctx.fail(("estimator", "false_alarm"), f"must lie in (0, 1) (got {fa:g})")
    chunk = _int(ctx, ("run", "chunk"), get("run", "chunk"), 1, 100_000)
    per_robot = _int(ctx, ("run", "cases_per_robot"), get("run", "cases_per_robot"), 1, MAX_CASES)
    free = _num(ctx, ("contact", "free_fraction"), get("contact", "free_fraction"), 0.0, 1.0)
    hold_ms = _int(ctx, ("contact", "hold_ms"), get("contact", "hold_ms"), 1, 10_000)
    app_deg = _num(ctx, ("contact", "approach_deg"), get("contact", "approach_deg"), 0.0, 45.0)
    app_n = _int(ctx, ("contact", "approach_samples"), get("contact", "approach_samples"), 1, 1000)
    dur = _num(ctx, ("calibration", "duration_s"), get("calibration", "duration_s"), 1.0, 3600.0)
    rate = _num(ctx, ("calibration", "rate_Hz"), get("calibration", "rate_Hz"), 0.01, 1000.0)
    legs = _int(ctx, ("calibration", "legs"), get("calibration", "legs"), 2, 1000)
    b_lo = _num(ctx, ("calibration", "beta_min_deg"), get("calibration", "beta_min_deg"), 0.0,
                beta_hi)  # fmt: skip
    b_hi = _num(ctx, ("calibration", "beta_max_deg"), get("calibration", "beta_max_deg"), b_lo,
                beta_hi)  # fmt: skip
    val_s = _num(ctx, ("calibration", "validation_s"), get("calibration", "validation_s"), 0.0,
                 3600.0)  # fmt: skip
    if dur * rate / legs < 4:
        raise ctx.fail(("calibration", "rate_Hz"), "fewer than 4 samples per leg: sample faster")
    return SweepSpec(
        robot=robot,
        robot_ref=robot_ref,
        cases=cases,
        seed=seed,
        tension_noise_N=dist("noise", "tension_N"),
        youngs_modulus_rel=dist("model_error", "youngs_modulus_rel"),
        hole_radius_rel=dist("model_error", "hole_radius_rel"),
        length_rel=dist("model_error", "length_rel"),
        friction_mu=dist("friction", "mu"),
        contact_kind=_choice_str(
            ctx, ("contact", "kind"), get("contact", "kind"), ("force", "moment")
        ),
        contact_unit=unit,
        contact_sigma=dist("contact", "sigma"),
        contact_torque_Nmm=dist("contact", "torque_Nmm"),
        contact_angle_deg=dist("contact", "angle_deg"),
        alpha_deg=dist("joints", "alpha_deg"),
        beta_deg=dist("joints", "beta_deg", hi=beta_hi),
        estimator_noise_N=est_noise,
        estimator_false_alarm=fa,
        estimator_baseline=_choice_str(
            ctx, ("estimator", "baseline"), get("estimator", "baseline"), BASELINES
        ),
        estimator_observation=_choice_str(
            ctx, ("estimator", "observation"), get("estimator", "observation"), OBSERVATIONS
        ),
        reference_hold=_choice_str(ctx, ("reference", "hold"), get("reference", "hold"), HOLDS),
        chunk=chunk,
        estimator_uncertainty=_choice_str(
            ctx, ("estimator", "uncertainty"), get("estimator", "uncertainty"), UNCERTAINTIES
        ),
        estimator_test=_choice_str(
            ctx, ("estimator", "test"), get("estimator", "test"), ("estimator", "cumulative")
        ),
        estimator_stick_policy=_choice_str(
            ctx, ("estimator", "stick_policy"), get("estimator", "stick_policy"), STICK_POLICIES
        ),
        contact_free_fraction=free,
        contact_hold_ms=hold_ms,
        contact_approach_deg=app_deg,
        contact_approach_samples=app_n,
        calibration_duration_s=dur,
        calibration_rate_Hz=rate,
        calibration_legs=legs,
        calibration_beta_deg=(b_lo, b_hi),
        calibration_validation_s=val_s,
        cases_per_robot=per_robot,
        source=source,
        text=text,
    )


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file."""
    p = Path(path)
    return parse_sweep(read_text(p, SweepFileError), source=str(p), base_dir=p.parent)
