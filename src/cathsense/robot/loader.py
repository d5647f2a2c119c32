"""Load and validate robot description TOML files (the key contract of issue 2).

Errors name the file, the field and its line: ``robot.toml:7: units[2].length_mm:
must be > 0 (got -1.0)``. Units are numbered from 1 (base) as in PHYSICS.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from cathsense.errors import CathsenseError
from cathsense.robot.description import Actuation, Cables, Drive, Gravity, Robot, Unit
from cathsense.util.toml_lines import TomlContext, field_name, read_text

BUILTIN_NAMES = ("article-3unit", "article-1unit")
DEFAULT_ROBOT = "article-3unit"


class RobotFileError(CathsenseError, ValueError):
    """A robot description is malformed; the message names file, line and field."""


# --- schema -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Field:
    kind: str  # "float" | "int" | "str" | "vec3"
    check: Callable[[Any], str | None] | None = None
    required: bool = True


def _positive(v: float) -> str | None:
    return None if v > 0 else f"must be > 0 (got {v})"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else f"must be >= 0 (got {v})"


def _poisson(v: float) -> str | None:
    return None if -1.0 < v < 0.5 else f"must lie in (-1, 0.5) (got {v})"


def _efficiency(v: float) -> str | None:
    return None if 0.0 < v <= 1.0 else f"must lie in (0, 1] (got {v})"


def _beta_max(v: float) -> str | None:
    return None if 0.0 < v <= 180.0 else f"joint limit must lie in (0, 180] deg (got {v})"


def _disks(v: int) -> str | None:
    return None if v >= 1 else f"must be >= 1 (got {v})"


UNIT_FIELDS: dict[str, _Field] = {
    "length_mm": _Field("float", _positive),
    "backbone_diameter_mm": _Field("float", _positive),
    "backbone_inner_diameter_mm": _Field("float", _non_negative),
    "youngs_modulus_GPa": _Field("float", _positive),
    "poisson_ratio": _Field("float", _poisson),
    "disks": _Field("int", _disks),
    "disk_diameter_mm": _Field("float", _positive),
    "disk_thickness_mm": _Field("float", _positive),
    "hole_radius_mm": _Field("float", _positive),
    "beta_max_deg": _Field("float", _beta_max),
    "hole_offset_deg": _Field("float", None, required=False),
}
CABLE_FIELDS: dict[str, _Field] = {
    "diameter_mm": _Field("float", _positive),
    "youngs_modulus_GPa": _Field("float", _positive),
    "routed_length_mm": _Field("float", _non_negative),
    "min_tension_N": _Field("float", _non_negative),
}
ACTUATION_FIELDS: dict[str, _Field] = {
    "drum_radius_mm": _Field("float", _positive),
    "gear_ratio": _Field("float", _positive),
    "efficiency": _Field("float", _efficiency),
    "torque_constant_Nm_per_A": _Field("float", _non_negative),
}
GRAVITY_FIELDS: dict[str, _Field] = {
    "vector_m_s2": _Field("vec3"),
    "linear_density_kg_m": _Field("float", _non_negative),
}
# optional; a file without [drive] gets Drive()'s defaults (the sim backend's motor)
DRIVE_FIELDS: dict[str, _Field] = {
    "rotor_inertia_kg_m2": _Field("float", _positive),
    "viscous_friction_Nm_s_per_rad": _Field("float", _non_negative),
    "coulomb_friction_Nm": _Field("float", _non_negative),
    "relative_std": _Field("float", _non_negative, required=False),
}
TOP_KEYS = {"name", "unit_defaults", "units", "cables", "actuation", "gravity", "drive"}


class _Ctx(TomlContext[RobotFileError]):
    def __init__(self, source: str, text: str) -> None:
        super().__init__(source, text, RobotFileError)

    def fail(
        self, path: tuple[Any, ...], message: str, origins: Mapping[str, Any] | None = None
    ) -> RobotFileError:
        """Error at ``path``; a unit value inherited from [unit_defaults] (per ``origins``,
        key -> path where it was set) is reported at the line that set it."""
        origin = origins.get(path[-1]) if origins is not None and path else None
        if origin is not None and tuple(origin) != tuple(path):
            message = f"{message} (inherited by {field_name(path[:-1])})"
            path = tuple(origin)
        return super().fail(path, message)


# --- validation ---------------------------------------------------------------------------


def _coerce(ctx: _Ctx, path: tuple[Any, ...], spec: _Field, value: Any) -> Any:
    if spec.kind == "float":
        v: float = ctx.number(path, value)
    elif spec.kind == "int":
        v = ctx.integer(path, value)
    elif spec.kind == "str":
        return ctx.string(path, value)
    elif spec.kind == "vec3":
        ok = isinstance(value, list) and len(value) == 3
        ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
        if not ok:
            raise ctx.fail(path, f"expected a list of 3 numbers, got {value!r}")
        return tuple(float(x) for x in value)
    else:  # pragma: no cover - schema bug
        raise AssertionError(spec.kind)
    if spec.check is not None:
        problem = spec.check(v)
        if problem:
            raise ctx.fail(path, problem)
    return v


def _table(
    ctx: _Ctx, path: tuple[Any, ...], data: Any, fields: Mapping[str, _Field]
) -> dict[str, Any]:
    table = ctx.table(path, data, fields)
    return {key: _coerce(ctx, (*path, key), fields[key], value) for key, value in table.items()}


def _require(
    ctx: _Ctx, path: tuple[Any, ...], values: dict[str, Any], fields: Mapping[str, _Field]
) -> None:
    ctx.require(path, values, (key for key, spec in fields.items() if spec.required))


def parse_robot(text: str, source: str = "<string>") -> Robot:
    """Parse and validate robot TOML ``text``; ``source`` names it in errors."""
    ctx = _Ctx(source, text)
    data = ctx.table((), ctx.parse(), TOP_KEYS)
    ctx.require(("name",), data, ["name"])
    name = _coerce(ctx, ("name",), _Field("str"), data["name"])
    defaults = _table(ctx, ("unit_defaults",), data.get("unit_defaults", {}), UNIT_FIELDS)
    raw_units = data.get("units")
    if not isinstance(raw_units, list) or not raw_units:
        raise ctx.fail(("units",), "missing field 'units': at least one [[units]] table")
    n = len(raw_units)
    units = []
    origins: list[dict[str, tuple[Any, ...]]] = []  # key -> path where the value was set
    for i, raw in enumerate(raw_units, start=1):
        path = ("units", i)
        own = _table(ctx, path, raw, UNIT_FIELDS)
        values = {**defaults, **own}
        origins.append({k: ((*path, k) if k in own else ("unit_defaults", k)) for k in values})
        _require(ctx, path, values, UNIT_FIELDS)
        units.append(_build_unit(ctx, path, values, i, n, origins[-1]))
    cab = _table(ctx, ("cables",), data.get("cables", {}), CABLE_FIELDS)
    _require(ctx, ("cables",), cab, CABLE_FIELDS)
    act = _table(ctx, ("actuation",), data.get("actuation", {}), ACTUATION_FIELDS)
    _require(ctx, ("actuation",), act, ACTUATION_FIELDS)
    gravity = None
    if "gravity" in data:
        grav = _table(ctx, ("gravity",), data["gravity"], GRAVITY_FIELDS)
        _require(ctx, ("gravity",), grav, GRAVITY_FIELDS)
        gravity = Gravity(grav["vector_m_s2"], grav["linear_density_kg_m"])
    drive = Drive()
    if "drive" in data:
        drv = _table(ctx, ("drive",), data["drive"], DRIVE_FIELDS)
        _require(ctx, ("drive",), drv, DRIVE_FIELDS)
        drive = Drive(
            rotor_inertia_kg_m2=drv["rotor_inertia_kg_m2"],
            viscous_Nm_s_per_rad=drv["viscous_friction_Nm_s_per_rad"],
            coulomb_Nm=drv["coulomb_friction_Nm"],
            relative_std=drv.get("relative_std", Drive.relative_std),
        )
    cables = Cables(
        diameter=cab["diameter_mm"] * 1e-3,
        youngs_modulus=cab["youngs_modulus_GPa"] * 1e9,
        routed_length=cab["routed_length_mm"] * 1e-3,
        min_tension=cab["min_tension_N"],
    )
    for i, u in enumerate(units, start=1):
        if u.hole_radius + cables.diameter / 2 > u.disk_diameter / 2:
            raise ctx.fail(
                ("units", i, "hole_radius_mm"),
                f"hole at radius {u.hole_radius * 1e3:g} mm with a "
                f"{cables.diameter * 1e3:g} mm cable lies outside the "
                f"{u.disk_diameter * 1e3:g} mm disk",
                origins[i - 1],
            )
    actuation = Actuation(
        drum_radius=act["drum_radius_mm"] * 1e-3,
        gear_ratio=act["gear_ratio"],
        efficiency=act["efficiency"],
        torque_constant_Nm_per_A=act["torque_constant_Nm_per_A"],
    )
    return Robot(name, tuple(units), cables, actuation, gravity, source=source, drive=drive)


def _build_unit(
    ctx: _Ctx,
    path: tuple[Any, ...],
    v: dict[str, Any],
    i: int,
    n: int,
    origins: Mapping[str, Any],
) -> Unit:
    if v["backbone_inner_diameter_mm"] >= v["backbone_diameter_mm"]:
        raise ctx.fail(
            (*path, "backbone_inner_diameter_mm"),
            f"must be smaller than backbone_diameter_mm ({v['backbone_diameter_mm']})",
            origins,
        )
    if v["hole_radius_mm"] <= v["backbone_diameter_mm"] / 2:
        raise ctx.fail(
            (*path, "hole_radius_mm"),
            f"hole radius {v['hole_radius_mm']} mm lies inside the backbone",
            origins,
        )
    offset_deg = v.get("hole_offset_deg", (i - 1) * 360.0 / (3 * n))
    return Unit(
        length=v["length_mm"] * 1e-3,
        backbone_diameter=v["backbone_diameter_mm"] * 1e-3,
        backbone_inner_diameter=v["backbone_inner_diameter_mm"] * 1e-3,
        youngs_modulus=v["youngs_modulus_GPa"] * 1e9,
        poisson_ratio=v["poisson_ratio"],
        disks=v["disks"],
        disk_diameter=v["disk_diameter_mm"] * 1e-3,
        disk_thickness=v["disk_thickness_mm"] * 1e-3,
        hole_radius=v["hole_radius_mm"] * 1e-3,
        hole_offset=math.radians(offset_deg),
        beta_max=math.radians(v["beta_max_deg"]),
    )


def load_robot(name_or_path: str | Path = DEFAULT_ROBOT) -> Robot:
    """Load a built-in robot by name or a TOML file by path."""
    key = str(name_or_path)
    if key in BUILTIN_NAMES:
        res = resources.files("cathsense.robot") / "builtin" / f"{key}.toml"
        return parse_robot(res.read_text(encoding="utf-8"), source=f"<built-in {key}>")
    path = Path(key)
    if not path.is_file():
        raise RobotFileError(
            f"{key}: no such robot file, and not a built-in robot "
            f"(built-ins: {', '.join(BUILTIN_NAMES)})"
        )
    return parse_robot(read_text(key, RobotFileError), source=str(path))


def robot_to_dict(robot: Robot) -> dict[str, Any]:
    """The validated description in the TOML contract's units (JSON-ready)."""
    units = []
    for u in robot.units:
        units.append(
            {
                "length_mm": u.length * 1e3,
                "backbone_diameter_mm": u.backbone_diameter * 1e3,
                "backbone_inner_diameter_mm": u.backbone_inner_diameter * 1e3,
                "youngs_modulus_GPa": u.youngs_modulus * 1e-9,
                "poisson_ratio": u.poisson_ratio,
                "disks": u.disks,
                "disk_diameter_mm": u.disk_diameter * 1e3,
                "disk_thickness_mm": u.disk_thickness * 1e3,
                "hole_radius_mm": u.hole_radius * 1e3,
                "hole_offset_deg": math.degrees(u.hole_offset),
                "beta_max_deg": math.degrees(u.beta_max),
                "bending_stiffness_Nm2": u.bending_stiffness,
                "torsional_stiffness_Nm2": u.torsional_stiffness,
            }
        )
    out: dict[str, Any] = {
        "name": robot.name,
        "source": robot.source,
        "units": units,
        "cables": {
            "diameter_mm": robot.cables.diameter * 1e3,
            "youngs_modulus_GPa": robot.cables.youngs_modulus * 1e-9,
            "routed_length_mm": robot.cables.routed_length * 1e3,
            "min_tension_N": robot.cables.min_tension,
        },
        "actuation": {
            "drum_radius_mm": robot.actuation.drum_radius * 1e3,
            "gear_ratio": robot.actuation.gear_ratio,
            "efficiency": robot.actuation.efficiency,
            "torque_constant_Nm_per_A": robot.actuation.torque_constant_Nm_per_A,
        },
    }
    out["drive"] = {
        "rotor_inertia_kg_m2": robot.drive.rotor_inertia_kg_m2,
        "viscous_friction_Nm_s_per_rad": robot.drive.viscous_Nm_s_per_rad,
        "coulomb_friction_Nm": robot.drive.coulomb_Nm,
        "relative_std": robot.drive.relative_std,
    }
    if robot.gravity is not None:
        out["gravity"] = {
            "vector_m_s2": list(robot.gravity.vector_m_s2),
            "linear_density_kg_m": robot.gravity.linear_density_kg_m,
        }
    return out


_DERIVED_KEYS = frozenset({"source", "bending_stiffness_Nm2", "torsional_stiffness_Nm2"})


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string literal is a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def robot_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Robot:
    """Inverse of :func:`robot_to_dict`, through the validating parser (so a stored robot
    is checked like a file; derived keys are recomputed)."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    arrays: list[tuple[str, list[Mapping[str, Any]]]] = []
    for k, v in data.items():
        if k in _DERIVED_KEYS or v is None:
            continue
        if isinstance(v, Mapping):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for name, rows in arrays:
        for row in rows:
            lines.append(f"[[{name}]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in row.items() if k not in _DERIVED_KEYS]
    for name, table in tables:
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if v is not None]
    return parse_robot("\n".join(lines) + "\n", source=source)
