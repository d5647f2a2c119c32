"""The study definition: a TOML file validated like robot files (PHYSICS.md §6, check F).

Errors name the file, the line and the field (``study.toml:12: scenes[2].depth_mm: must
be > 0 (got -1.0)``); unknown keys are rejected. Parsing, line lookup and the number
checks are ``cathsense.util.toml_lines.TomlContext``, shared with the other loaders.

Layout (every table except [[scenes]] is optional; defaults shown in ``docs/study.md``)::

    name = "disengage"               # study name
    robot = "article-3unit"          # built-in name or path (relative to this file)
    seed = 1                         # trial-order randomisation
    [subjects]
    ids = ["S01", "S02"]             # pseudonymous IDs only (pattern ^[A-Z]{1,3}[0-9]{1,4}$)
    # or: count = 24                 # S01 … S24
    [protocol]
    conditions = ["torque", "vibrotactile"]   # balanced Latin square over these
    rest_min = 60.0                  # rest between stages (the article: at least 1 h)
    training_trials = 1              # per stage, before the recorded trials
    masking = "white noise over headphones"   # checklist item confirmed before each stage
    tlx = true                       # raw NASA-TLX after each condition
    trial_timeout_s = 180.0
    dt_ms = 20.0                     # virtual-environment step
    [feedback]                       # rendering of the estimated torque
    torque_gain = 1.0                # k of −k·N_c on the master
    master_max_torque_Nmm = 300.0
    glove_k_Hz_per_Nmm = 4.0
    glove_saturation_Nmm = 100.0
    glove_threshold_Nmm = 5.0
    glove_actuator = "voice-coil"
    glove_presence_margin_Nmm = 2.5  # while in contact: at least threshold + this on the glove
    master_presence_Nmm = 12.5       # while in contact: at least this torque on the master
    [estimator]
    tension_noise_N = 0.05
    release_debounce = 10      # samples (of dt_ms) below the release level to let go
    [[scenes]]                       # one table per trial scene
    name = "unit3-lateral"
    contact_unit = 3                 # 1-based; the unit in contact and driven by the master
    q_deg = [[0, 20], [0, 20], [90, 30]]   # start joint variables (α, β) per unit
    contact_sigma = 0.8              # arc fraction of the contact point at the start
    normal_deg = 0.0                 # contact normal in that cross-section, from its x axis
    depth_mm = 3.0                   # initial penetration
    stiffness_N_per_mm = 0.5         # tissue penalty stiffness
    obstacle_radius_mm = 8.0         # spherical obstacle
    count = 1                        # recorded trials of this scene per stage
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cathsense.errors import CathsenseError
from cathsense.util.toml_lines import TomlContext, fraction, non_negative, positive, read_text

CONDITIONS = ("torque", "vibrotactile")
SUBJECT_ID = re.compile(r"^[A-Z]{1,3}[0-9]{1,4}$")
ACTUATORS = ("ERM", "LRA", "voice-coil")


class StudyFileError(CathsenseError, ValueError):
    """A study definition is malformed; the message names file, line and field."""


def check_subject_id(sid: str) -> str | None:
    """Why ``sid`` is not a pseudonymous ID (e.g. ``S01``), or None."""
    if not isinstance(sid, str):
        return f"expected a string ID such as 'S01', got {sid!r}"
    if "@" in sid:
        return f"{sid!r} looks like an e-mail address; use pseudonymous IDs such as 'S01'"
    if not SUBJECT_ID.match(sid):
        return (
            f"{sid!r} is not a pseudonymous ID (1–3 capital letters then 1–4 digits, "
            "e.g. 'S01'); never put names in study files"
        )
    return None


@dataclass(frozen=True)
class Scene:
    """One trial scene. q_deg: ((α, β) deg per unit); contact_unit 1-based."""

    name: str
    contact_unit: int
    q_deg: tuple[tuple[float, float], ...]
    contact_sigma: float
    normal_deg: float
    depth_mm: float
    stiffness_N_per_mm: float
    obstacle_radius_mm: float
    count: int


@dataclass(frozen=True)
class Feedback:
    torque_gain: float = 1.0
    master_max_torque_Nmm: float = 300.0
    glove_k_Hz_per_Nmm: float = 4.0
    glove_saturation_Nmm: float = 100.0
    glove_threshold_Nmm: float = 5.0
    glove_actuator: str = "voice-coil"
    glove_presence_margin_Nmm: float = 2.5
    master_presence_Nmm: float = 12.5


#: samples of ``dt_ms`` a unit must stay below its release level before it is released
#: (EstimatorConfig.release_debounce): 0.2 s at the default 20 ms
RELEASE_DEBOUNCE = 10


@dataclass(frozen=True)
class StudyDefinition:
    name: str
    robot: str
    seed: int
    subjects: tuple[str, ...]
    conditions: tuple[str, ...]
    rest_min: float
    training_trials: int
    masking: str
    tlx: bool
    trial_timeout_s: float
    dt_ms: float
    feedback: Feedback
    tension_noise_N: float
    scenes: tuple[Scene, ...]
    release_debounce: int = RELEASE_DEBOUNCE
    source: str = "<string>"
    sha256: str = ""

    def order(self, subject: str) -> tuple[str, ...]:
        """This subject's condition order: row (index mod rows) of the balanced Latin square."""
        if subject not in self.subjects:
            raise ValueError(f"subject {subject!r} is not listed in {self.source}")
        rows = balanced_latin_square(len(self.conditions))
        row = rows[self.subjects.index(subject) % len(rows)]
        return tuple(self.conditions[k] for k in row)

    @property
    def balanced(self) -> bool:
        """Whether every order row is used equally often."""
        return len(self.subjects) % len(balanced_latin_square(len(self.conditions))) == 0

    @property
    def recorded_trials(self) -> int:
        return sum(s.count for s in self.scenes)


def balanced_latin_square(n: int) -> list[list[int]]:
    """Williams design: n rows (2n for odd n) in which every condition appears once per
    position and precedes every other condition equally often (first-order carryover)."""
    if n < 1:
        raise ValueError(f"need at least one condition, got {n}")
    first = [0]
    lo, hi = 1, n - 1
    for k in range(1, n):
        if k % 2:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


# --- parsing ------------------------------------------------------------------------------


_Ctx = TomlContext[StudyFileError]


def _bool(ctx: _Ctx, path: tuple[Any, ...], v: Any) -> bool:
    if not isinstance(v, bool):
        raise ctx.fail(path, f"expected true or false, got {v!r}")
    return v


TOP = {"name", "robot", "seed", "subjects", "protocol", "feedback", "estimator", "scenes"}
PROTOCOL = {
    "conditions",
    "rest_min",
    "training_trials",
    "masking",
    "tlx",
    "trial_timeout_s",
    "dt_ms",
}
SCENE = {
    "name",
    "contact_unit",
    "q_deg",
    "contact_sigma",
    "normal_deg",
    "depth_mm",
    "stiffness_N_per_mm",
    "obstacle_radius_mm",
    "count",
}
FEEDBACK = set(Feedback.__dataclass_fields__)


def _subjects(ctx: _Ctx, raw: Any) -> tuple[str, ...]:
    tab = ctx.table(("subjects",), raw, {"ids", "count"})
    if ("ids" in tab) == ("count" in tab):
        raise ctx.fail(("subjects",), "give exactly one of 'ids' or 'count'")
    if "count" in tab:
        n = ctx.integer(("subjects", "count"), tab["count"], 1)
        width = max(2, len(str(n)))
        return tuple(f"S{k:0{width}d}" for k in range(1, n + 1))
    ids = tab["ids"]
    if not isinstance(ids, list) or not ids:
        raise ctx.fail(("subjects", "ids"), "expected a non-empty list of IDs")
    for k, sid in enumerate(ids):
        if problem := check_subject_id(sid):
            raise ctx.fail(("subjects", "ids"), f"entry {k + 1}: {problem}")
    if len(set(ids)) != len(ids):
        dup = next(s for s in ids if ids.count(s) > 1)
        raise ctx.fail(("subjects", "ids"), f"duplicate ID {dup!r}")
    return tuple(ids)


def _scene(ctx: _Ctx, k: int, raw: Any, n_units: int | None) -> Scene:
    path: tuple[Any, ...] = ("scenes", k)
    tab = ctx.table(path, raw, SCENE)
    ctx.require(path, tab, ("name", "contact_unit", "q_deg", "depth_mm"))
    q = tab["q_deg"]
    ok = isinstance(q, list) and q and all(isinstance(r, list) and len(r) == 2 for r in q)
    if not ok:
        raise ctx.fail(
            (*path, "q_deg"), "expected a list of [alpha, beta] pairs (deg), one per unit"
        )
    qq = tuple((ctx.number((*path, "q_deg"), a), ctx.number((*path, "q_deg"), b)) for a, b in q)
    if n_units is not None and len(qq) != n_units:
        raise ctx.fail((*path, "q_deg"), f"{len(qq)} units given, the robot has {n_units}")
    for i, (_, b) in enumerate(qq, start=1):
        if b < 0:
            raise ctx.fail((*path, "q_deg"), f"unit {i}: beta must be >= 0 (got {b})")
    unit = ctx.integer((*path, "contact_unit"), tab["contact_unit"], 1)
    if unit > len(qq):
        raise ctx.fail((*path, "contact_unit"), f"unit {unit} beyond the {len(qq)} units of q_deg")
    scene = Scene(
        name=ctx.string((*path, "name"), tab["name"], strip=True),
        contact_unit=unit,
        q_deg=qq,
        contact_sigma=ctx.number((*path, "contact_sigma"), tab.get("contact_sigma", 0.8), fraction),
        normal_deg=ctx.number((*path, "normal_deg"), tab.get("normal_deg", 0.0)),
        depth_mm=ctx.number((*path, "depth_mm"), tab["depth_mm"], positive),
        stiffness_N_per_mm=ctx.number(
            (*path, "stiffness_N_per_mm"), tab.get("stiffness_N_per_mm", 0.5), positive
        ),
        obstacle_radius_mm=ctx.number(
            (*path, "obstacle_radius_mm"), tab.get("obstacle_radius_mm", 8.0), positive
        ),
        count=ctx.integer((*path, "count"), tab.get("count", 1), 1),
    )
    if scene.depth_mm >= scene.obstacle_radius_mm:
        raise ctx.fail((*path, "depth_mm"), "must be smaller than obstacle_radius_mm")
    return scene


def parse_study(
    text: str, source: str = "<string>", n_units: Callable[[str], int] | None = None
) -> StudyDefinition:
    """Parse and validate study TOML ``text``. ``n_units(robot)`` (optional) returns the
    robot's unit count so scene joint variables are checked against it."""
    ctx = _Ctx(source, text, StudyFileError)
    data = ctx.table((), ctx.parse(), TOP)
    name = ctx.string(("name",), data.get("name", Path(source).stem), strip=True)
    robot = ctx.string(("robot",), data.get("robot", "article-3unit"), strip=True)
    seed = ctx.integer(("seed",), data.get("seed", 1), 0)
    if "subjects" not in data:
        raise ctx.fail(("subjects",), "missing table [subjects] (ids = [...] or count = N)")
    subjects = _subjects(ctx, data["subjects"])
    pro = ctx.table(("protocol",), data.get("protocol", {}), PROTOCOL)
    conds = pro.get("conditions", list(CONDITIONS))
    if not isinstance(conds, list) or not conds:
        raise ctx.fail(("protocol", "conditions"), "expected a non-empty list")
    for c in conds:
        if c not in CONDITIONS:
            raise ctx.fail(
                ("protocol", "conditions"),
                f"unknown condition {c!r} (known: {', '.join(CONDITIONS)})",
            )
    if len(set(conds)) != len(conds):
        raise ctx.fail(("protocol", "conditions"), "a condition is listed twice")
    fb_raw = ctx.table(("feedback",), data.get("feedback", {}), FEEDBACK)
    fb_vals: dict[str, Any] = {}
    for key, val in fb_raw.items():
        p = ("feedback", key)
        if key == "glove_actuator":
            if val not in ACTUATORS:
                raise ctx.fail(p, f"unknown actuator {val!r} (known: {', '.join(ACTUATORS)})")
            fb_vals[key] = val
        elif key in ("torque_gain", "glove_threshold_Nmm", "master_presence_Nmm"):
            fb_vals[key] = ctx.number(p, val, non_negative)
        else:
            fb_vals[key] = ctx.number(p, val, positive)
    feedback = Feedback(**fb_vals)
    if feedback.glove_threshold_Nmm >= feedback.glove_saturation_Nmm:
        raise ctx.fail(("feedback", "glove_threshold_Nmm"), "must be below glove_saturation_Nmm")
    est = ctx.table(
        ("estimator",), data.get("estimator", {}), {"tension_noise_N", "release_debounce"}
    )
    noise = ctx.number(("estimator", "tension_noise_N"), est.get("tension_noise_N", 0.05), positive)
    release = ctx.integer(
        ("estimator", "release_debounce"), est.get("release_debounce", RELEASE_DEBOUNCE), 1
    )
    raw_scenes = data.get("scenes")
    if not isinstance(raw_scenes, list) or not raw_scenes:
        raise ctx.fail(("scenes",), "missing field 'scenes': at least one [[scenes]] table")
    units = None
    if n_units is not None:
        try:
            units = n_units(robot)
        except ValueError as exc:
            raise ctx.fail(("robot",), str(exc)) from None
    scenes = tuple(_scene(ctx, k, raw, units) for k, raw in enumerate(raw_scenes, start=1))
    names = [s.name for s in scenes]
    for k, nm in enumerate(names, start=1):
        if names.index(nm) != k - 1:
            raise ctx.fail(("scenes", k, "name"), f"duplicate scene name {nm!r}")
    return StudyDefinition(
        name=name,
        robot=robot,
        seed=seed,
        subjects=subjects,
        conditions=tuple(conds),
        rest_min=ctx.number(("protocol", "rest_min"), pro.get("rest_min", 60.0), non_negative),
        training_trials=ctx.integer(
            ("protocol", "training_trials"), pro.get("training_trials", 1), 0
        ),
        masking=ctx.string(
            ("protocol", "masking"), pro.get("masking", "white noise over headphones"), strip=True
        ),
        tlx=_bool(ctx, ("protocol", "tlx"), pro.get("tlx", True)),
        trial_timeout_s=ctx.number(
            ("protocol", "trial_timeout_s"), pro.get("trial_timeout_s", 180.0), positive
        ),
        dt_ms=ctx.number(("protocol", "dt_ms"), pro.get("dt_ms", 20.0), positive),
        feedback=feedback,
        tension_noise_N=noise,
        release_debounce=release,
        scenes=scenes,
        source=source,
        sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
    )


def _robot_units(base: Path | None) -> Callable[[str], int]:
    def n_units(name: str) -> int:
        from cathsense.robot import BUILTIN_NAMES, load_robot

        key = name
        if name not in BUILTIN_NAMES and base is not None and not Path(name).is_absolute():
            key = str(base / name)
        return load_robot(key).n_units

    return n_units


def load_study(path: str | Path) -> StudyDefinition:
    """Load and validate a study TOML file (the robot is loaded to check scene sizes)."""
    p = Path(path)
    if not p.is_file():
        raise StudyFileError(f"{p}: no such study file")
    return parse_study(read_text(p, StudyFileError), source=str(p), n_units=_robot_units(p.parent))


def resolve_robot_path(study: StudyDefinition) -> str:
    """The robot name, or its path resolved relative to the study file."""
    from cathsense.robot import BUILTIN_NAMES

    if study.robot in BUILTIN_NAMES or Path(study.robot).is_absolute():
        return study.robot
    return str(Path(study.source).parent / study.robot)
