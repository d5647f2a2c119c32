"""Scene files: tissue obstacles and a start configuration for the simulated robot.

A scene is a TOML file (errors name the file, the line and the field, like robot files)::

    name = "disengage"
    robot = "article-3unit"          # optional: the robot the scene was made for

    [start]
    q_deg = [[0, 20], [0, 20], [90, 30]]   # (alpha_i, beta_i) per unit, base first
    selected_unit = 3                      # optional, 1-based: the unit the master starts on

    [[obstacles]]
    type = "sphere"                 # sphere | plane | cylinder (a vessel wall, robot inside)
    radius_mm = 8.0
    stiffness_N_per_mm = 0.5        # point penalty of the quasi-static plant
    stiffness_N_per_mm2 = 0.1       # distributed penalty of the Cosserat plant
    friction = 0.0                  # optional Coulomb coefficient (Cosserat plant only)
    centre_mm = [0, 20, 100]        # absolute position in frame {0} ...
    [obstacles.touch]               # ... or placed against the start configuration:
    unit = 3                        #   1-based unit, arc fraction sigma of that unit,
    sigma = 0.8                     #   normal_deg: direction of the push on the robot in
    normal_deg = 0.0                #   the cross-section frame there, depth_mm: how far
    depth_mm = 3.0                  #   the surface reaches into the backbone's surface

Planes take ``point_mm`` and ``normal`` (towards the free side; or ``touch``), cylinders
``point_mm``, ``axis`` and ``radius_mm`` (no ``touch``). Positions are in frame {0}, mm
in the file, SI in the :class:`Scene`. The backbone counts as a tube of its own radius.
Built-in scenes: :data:`BUILTIN_SCENES` (``load_scene("disengage", robot)``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.kinematics import arc_points, forward
from cathsense.robot import Robot
from cathsense.sim.loads import CylinderWall, Plane, Sphere
from cathsense.statics import PointLoad
from cathsense.util.toml_lines import TomlContext, line_index, non_negative, positive, read_text
from cathsense.util.types import FloatArray

Shape = Plane | Sphere | CylinderWall
BUILTIN_SCENES = ("disengage", "free", "vessel")
OBSTACLE_TYPES = ("sphere", "plane", "cylinder")


class SceneFileError(CathsenseError, ValueError):
    """A scene file is malformed; the message names file, line and field."""


@dataclass(frozen=True)
class SceneObstacle:
    """One obstacle: its shape (the reference simulator's type, distributed stiffness in
    N/m²) and the point-penalty stiffness (N/m) the quasi-static plant uses."""

    shape: Shape
    point_stiffness_N_m: float

    @property
    def kind(self) -> str:
        return {Sphere: "sphere", Plane: "plane", CylinderWall: "cylinder"}[type(self.shape)]


@dataclass(frozen=True)
class Scene:
    """A validated scene. start_q: (N, 2) rad; selected_unit: 0-based."""

    name: str
    start_q: FloatArray
    obstacles: tuple[SceneObstacle, ...]
    selected_unit: int = 0
    robot_name: str | None = None
    description: str = ""
    source: str = "<scene>"

    @property
    def shapes(self) -> tuple[Shape, ...]:
        """The obstacles as the reference simulator takes them."""
        return tuple(o.shape for o in self.obstacles)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description in SI units (stored in recordings)."""
        obs: list[dict[str, Any]] = []
        for o in self.obstacles:
            s = o.shape
            d: dict[str, Any] = {"type": o.kind, "stiffness_N_m": o.point_stiffness_N_m}
            d["stiffness_N_m2"] = s.stiffness_N_m2
            d["friction"] = s.friction
            if isinstance(s, Sphere):
                d.update(centre_m=list(map(float, s.centre)), radius_m=float(s.radius))
            elif isinstance(s, Plane):
                d.update(point_m=list(map(float, s.point)), normal=list(map(float, s.normal)))
            else:
                d.update(
                    point_m=list(map(float, s.point)),
                    axis=list(map(float, s.axis)),
                    radius_m=float(s.radius),
                )
            obs.append(d)
        return {
            "name": self.name,
            "source": self.source,
            "robot": self.robot_name,
            "description": self.description,
            "start_q_rad": self.start_q.tolist(),
            "selected_unit": self.selected_unit + 1,
            "obstacles": obs,
        }


# --- parsing ------------------------------------------------------------------------------


_SUB = re.compile(r"^\s*\[\s*obstacles\.touch\s*\]")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


def _scene_lines(text: str) -> dict[tuple[Any, ...], int]:
    """The robot loader's line index, plus ``[obstacles.touch]`` sub-tables filed under
    their obstacle: ("obstacles", k, "touch"[, key])."""
    index = line_index(text)
    k = 0
    in_touch = False
    for n, line in enumerate(text.splitlines(), start=1):
        if re.match(r"^\s*\[\[\s*obstacles\s*\]\]", line):
            k += 1
            in_touch = False
        elif _SUB.match(line):
            in_touch = True
            index.setdefault(("obstacles", k, "touch"), n)
        elif line.lstrip().startswith("["):
            in_touch = False
        elif in_touch and (m := _KEY.match(line)):
            index.setdefault(("obstacles", k, "touch", m.group(1)), n)
    return index


_Ctx = TomlContext[SceneFileError]


def _vec3(ctx: _Ctx, path: tuple[Any, ...], v: Any, nonzero: bool = False) -> FloatArray:
    if not (isinstance(v, list) and len(v) == 3):
        raise ctx.fail(path, f"expected a list of 3 numbers, got {v!r}")
    arr = np.array([ctx.number(path, x) for x in v])
    if nonzero and not np.linalg.norm(arr) > 0:
        raise ctx.fail(path, "must not be the zero vector")
    return arr


_OBSTACLE_KEYS = {
    "sphere": {
        "type",
        "radius_mm",
        "centre_mm",
        "touch",
        "stiffness_N_per_mm",
        "stiffness_N_per_mm2",
        "friction",
    },
    "plane": {
        "type",
        "point_mm",
        "normal",
        "touch",
        "stiffness_N_per_mm",
        "stiffness_N_per_mm2",
        "friction",
    },
    "cylinder": {
        "type",
        "point_mm",
        "axis",
        "radius_mm",
        "stiffness_N_per_mm",
        "stiffness_N_per_mm2",
        "friction",
    },
}
_TOUCH_KEYS = {"unit", "sigma", "normal_deg", "depth_mm"}


def _touch(
    ctx: _Ctx, path: tuple[Any, ...], raw: Any, robot: Robot, q: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    """(backbone point p (3,), push direction n (3,), depth m) of a ``touch`` table."""
    t = ctx.table(path, raw, _TOUCH_KEYS)
    ctx.require(path, t, _TOUCH_KEYS)
    unit = t["unit"]
    if isinstance(unit, bool) or not isinstance(unit, int):
        raise ctx.fail((*path, "unit"), f"expected an integer, got {unit!r}")
    if not 1 <= unit <= robot.n_units:
        raise ctx.fail((*path, "unit"), f"must lie in 1…{robot.n_units} (got {unit})")
    sigma = ctx.number((*path, "sigma"), t["sigma"])
    if not 0.0 <= sigma <= 1.0:
        raise ctx.fail((*path, "sigma"), f"must lie in [0, 1] (got {sigma})")
    ang = math.radians(ctx.number((*path, "normal_deg"), t["normal_deg"]))
    depth = ctx.number((*path, "depth_mm"), t["depth_mm"], non_negative) * 1e-3
    pose = arc_points(robot, q, unit - 1, [sigma])[0]
    n = pose[:3, :3] @ np.array([math.cos(ang), math.sin(ang), 0.0])
    return pose[:3, 3], n, depth


def _obstacle(ctx: _Ctx, k: int, raw: Any, robot: Robot, q: FloatArray) -> SceneObstacle:
    path: tuple[Any, ...] = ("obstacles", k)
    if not isinstance(raw, dict):
        raise ctx.fail(path, f"expected a table, got {type(raw).__name__}")
    kind = raw.get("type")
    if kind not in OBSTACLE_TYPES:
        raise ctx.fail(
            (*path, "type"), f"expected one of {', '.join(OBSTACLE_TYPES)}, got {kind!r}"
        )
    ctx.table(path, raw, _OBSTACLE_KEYS[kind])
    k_pt = ctx.number((*path, "stiffness_N_per_mm"), raw.get("stiffness_N_per_mm", 0.5), positive)
    k_d = ctx.number((*path, "stiffness_N_per_mm2"), raw.get("stiffness_N_per_mm2", 0.1), positive)
    mu = ctx.number((*path, "friction"), raw.get("friction", 0.0), non_negative)
    r_rod = 0.5 * max(u.backbone_diameter for u in robot.units)

    def need(key: str) -> Any:
        ctx.require(path, raw, [key])
        return raw[key]

    shape: Shape
    if kind == "sphere":
        radius = ctx.number((*path, "radius_mm"), need("radius_mm"), positive) * 1e-3
        if ("centre_mm" in raw) == ("touch" in raw):
            raise ctx.fail(path, "give exactly one of 'centre_mm' and 'touch'")
        if "touch" in raw:
            p, n, depth = _touch(ctx, (*path, "touch"), raw["touch"], robot, q)
            centre = p - (radius + r_rod - depth) * n
        else:
            centre = _vec3(ctx, (*path, "centre_mm"), raw["centre_mm"]) * 1e-3
        shape = Sphere(centre, radius, stiffness_N_m2=k_d * 1e6, friction=mu)
    elif kind == "plane":
        if "touch" in raw:
            if "point_mm" in raw or "normal" in raw:
                raise ctx.fail(path, "give 'touch' or 'point_mm' and 'normal', not both")
            p, n, depth = _touch(ctx, (*path, "touch"), raw["touch"], robot, q)
            point, normal = p - (r_rod - depth) * n, n
        else:
            point = _vec3(ctx, (*path, "point_mm"), need("point_mm")) * 1e-3
            normal = _vec3(ctx, (*path, "normal"), need("normal"), nonzero=True)
            normal = normal / np.linalg.norm(normal)
        shape = Plane(point, normal, stiffness_N_m2=k_d * 1e6, friction=mu)
    else:
        point = _vec3(ctx, (*path, "point_mm"), need("point_mm")) * 1e-3
        axis = _vec3(ctx, (*path, "axis"), need("axis"), nonzero=True)
        radius = ctx.number((*path, "radius_mm"), need("radius_mm"), positive) * 1e-3
        if radius <= r_rod:
            raise ctx.fail((*path, "radius_mm"), "must exceed the backbone radius")
        shape = CylinderWall(
            point, axis / np.linalg.norm(axis), radius, stiffness_N_m2=k_d * 1e6, friction=mu
        )
    return SceneObstacle(shape, k_pt * 1e3)


def parse_scene(text: str, robot: Robot, source: str = "<string>") -> Scene:
    """Parse and validate scene TOML ``text`` for ``robot``; ``source`` names it in errors."""
    ctx = _Ctx(source, text, SceneFileError, _scene_lines(text))
    data = ctx.table((), ctx.parse(), {"name", "robot", "description", "start", "obstacles"})
    name = ctx.string(("name",), data.get("name"))
    robot_name = data.get("robot")
    if robot_name is not None and (not isinstance(robot_name, str) or not robot_name):
        raise ctx.fail(("robot",), f"expected a robot name, got {robot_name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.fail(("description",), "expected a string")
    start = ctx.table(("start",), data.get("start", {}), {"q_deg", "selected_unit"})
    n = robot.n_units
    q = np.zeros((n, 2))
    if "q_deg" in start:
        rows = start["q_deg"]
        if not isinstance(rows, list) or len(rows) != n:
            got = len(rows) if isinstance(rows, list) else type(rows).__name__
            raise ctx.fail(
                ("start", "q_deg"),
                f"expected {n} [alpha, beta] pairs for robot '{robot.name}', got {got}",
            )
        for i, row in enumerate(rows):
            if not (isinstance(row, list) and len(row) == 2):
                raise ctx.fail(("start", "q_deg"), f"unit {i + 1}: expected [alpha, beta]")
            a = ctx.number(("start", "q_deg"), row[0])
            b = ctx.number(("start", "q_deg"), row[1])
            if not 0.0 <= math.radians(b) <= robot.units[i].beta_max + 1e-12:
                raise ctx.fail(
                    ("start", "q_deg"),
                    f"unit {i + 1}: beta {b} deg outside [0, "
                    f"{math.degrees(robot.units[i].beta_max):g}] deg",
                )
            q[i] = math.radians(a), math.radians(b)
    sel = start.get("selected_unit", n)
    if isinstance(sel, bool) or not isinstance(sel, int) or not 1 <= sel <= n:
        raise ctx.fail(("start", "selected_unit"), f"must be an integer in 1…{n} (got {sel!r})")
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ctx.fail(("obstacles",), "expected [[obstacles]] tables")
    obstacles = tuple(_obstacle(ctx, k, raw, robot, q) for k, raw in enumerate(raw_obs, start=1))
    return Scene(name, q, obstacles, sel - 1, robot_name, description, source)


def load_scene(name_or_path: str | Path, robot: Robot) -> Scene:
    """A built-in scene by name, or a scene TOML file by path, for ``robot``."""
    key = str(name_or_path)
    if key in BUILTIN_SCENES:
        res = resources.files("cathsense.runtime") / "scenes" / f"{key}.toml"
        return parse_scene(res.read_text(encoding="utf-8"), robot, source=f"<built-in {key}>")
    path = Path(key)
    if not path.is_file():
        raise SceneFileError(
            f"{key}: no such scene file, and not a built-in scene "
            f"(built-ins: {', '.join(BUILTIN_SCENES)})"
        )
    return parse_scene(read_text(key, SceneFileError), robot, source=str(path))


# --- geometry used by the quasi-static plant and the view ---------------------------------


def penetration(
    obstacle: SceneObstacle, points_m: FloatArray, rod_radius_m: float
) -> tuple[FloatArray, FloatArray]:
    """Depth (M,) of backbone points (M, 3) into the obstacle (> 0 = inside), and the unit
    direction (M, 3) in which the obstacle pushes each point."""
    s = obstacle.shape
    p = np.asarray(points_m, dtype=float)
    if isinstance(s, Sphere):
        d = p - s.centre
        dist = np.linalg.norm(d, axis=1)
        n = d / np.maximum(dist, 1e-12)[:, None]
        return s.radius + rod_radius_m - dist, n
    if isinstance(s, Plane):
        nrm = np.asarray(s.normal, dtype=float)
        nrm = nrm / np.linalg.norm(nrm)
        return rod_radius_m - (p - s.point) @ nrm, np.broadcast_to(nrm, p.shape).copy()
    ax = np.asarray(s.axis, dtype=float)
    ax = ax / np.linalg.norm(ax)
    d = p - s.point
    radial = d - (d @ ax)[:, None] * ax
    rho = np.linalg.norm(radial, axis=1)
    return rho + rod_radius_m - s.radius, -radial / np.maximum(rho, 1e-12)[:, None]


def contact_loads(
    robot: Robot,
    q: FloatArray,
    obstacles: tuple[SceneObstacle, ...] | list[SceneObstacle],
    sigma_grid: FloatArray,
    rod_radius_m: float,
    frames: FloatArray | None = None,
) -> list[PointLoad]:
    """The obstacles' point-penalty loads on the backbone at joint variables q (N, 2).

    Per unit and obstacle: the deepest of the backbone points at ``sigma_grid`` (K,) arc
    fractions (ascending, uniform), refined by a parabola through it and its neighbours
    (the depth is smooth in σ), loaded with k·depth along the obstacle's push direction.
    Units are 0-based, forces in {0}; ``frames`` (N + 1, 4, 4) from ``forward`` if given.
    The one contact search of the quasi-static plant (runtime and study alike).
    """
    if not obstacles:
        return []
    if frames is None:
        frames = forward(robot, q)
    sig = np.asarray(sigma_grid, dtype=float)
    n_s = len(sig)
    loads: list[PointLoad] = []
    for i in range(robot.n_units):
        pts = arc_points(robot, q, i, sig, frames)[:, :3, 3]
        for ob in obstacles:
            depth, _ = penetration(ob, pts, rod_radius_m)
            k = int(np.argmax(depth))
            if depth[k] <= 0.0:
                continue
            sigma = float(sig[k])
            if 0 < k < n_s - 1:
                a, b, c = depth[k - 1], depth[k], depth[k + 1]
                den = a - 2.0 * b + c
                if den < 0.0:
                    h = sig[1] - sig[0]
                    sigma = float(np.clip(sigma + 0.5 * h * (a - c) / den, 0.0, 1.0))
            p = arc_points(robot, q, i, [sigma], frames)[0, :3, 3][None]
            d, nrm = penetration(ob, p, rod_radius_m)
            if d[0] > 0.0:
                loads.append(PointLoad(i, sigma, force=ob.point_stiffness_N_m * d[0] * nrm[0]))
    return loads


__all__ = [
    "BUILTIN_SCENES",
    "Scene",
    "SceneFileError",
    "SceneObstacle",
    "contact_loads",
    "load_scene",
    "parse_scene",
    "penetration",
]
