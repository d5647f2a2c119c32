"""Scene files: built-ins load, bad input names file, line and field."""

from __future__ import annotations

import numpy as np
import pytest

from cathsense.kinematics import arc_points
from cathsense.robot import load_robot
from cathsense.runtime.scene import BUILTIN_SCENES, SceneFileError, load_scene, parse_scene
from cathsense.sim.loads import Sphere
from tests.tolerances import EXACT

ROBOT = load_robot("article-3unit")

GOOD = """name = "t"
[start]
q_deg = [[0, 20], [0, 20], [90, 30]]
[[obstacles]]
type = "sphere"
radius_mm = 10.0
[obstacles.touch]
unit = 3
sigma = 0.5
normal_deg = 45.0
depth_mm = 1.0
"""


@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_scenes_load(name: str) -> None:
    sc = load_scene(name, ROBOT)
    assert sc.name == name
    assert sc.start_q.shape == (3, 2)
    assert sc.to_dict()["name"] == name


def test_touch_places_sphere_at_depth() -> None:
    sc = parse_scene(GOOD, ROBOT)
    s = sc.obstacles[0].shape
    assert isinstance(s, Sphere)
    p = arc_points(ROBOT, sc.start_q, 2, [0.5])[0, :3, 3]
    r_rod = ROBOT.units[0].backbone_diameter / 2
    # the surface reaches depth_mm into the backbone's surface
    assert abs((s.radius + r_rod - np.linalg.norm(p - s.centre)) - 1e-3) < EXACT


def test_disengage_starts_in_contact_on_unit_3() -> None:
    from cathsense.runtime.plants import QuasiStaticPlant

    sc = load_scene("disengage", ROBOT)
    loads = QuasiStaticPlant(ROBOT, sc).contacts(sc.start_q)
    assert [ld.unit for ld in loads] == [2]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            GOOD.replace("radius_mm = 10.0", "radius_mm = -1.0"),
            "<s>:6: obstacles[1].radius_mm: must be > 0",
        ),
        (
            GOOD.replace('type = "sphere"', 'type = "cube"'),
            "<s>:5: obstacles[1].type: expected one of",
        ),
        (GOOD.replace("unit = 3", "unit = 4"), "<s>:8: obstacles[1].touch.unit: must lie in 1…3"),
        (GOOD.replace("[90, 30]]", "]"), "<s>:3: start.q_deg: expected 3 [alpha, beta] pairs"),
        (GOOD.replace("[90, 30]", "[90, 130]"), "start.q_deg: unit 3: beta 130.0 deg outside"),
        (
            GOOD.replace("depth_mm = 1.0", "depth_mm = 1.0\ncolour = 3"),
            "<s>:12: obstacles[1].touch.colour: unknown key",
        ),
        (GOOD.replace('name = "t"', "name = 3"), "<s>:1: name: expected a non-empty string"),
        (
            GOOD + '[[obstacles]]\ntype = "plane"\npoint_mm = [0, 0, 0]\nnormal = [0, 0, 0]\n',
            "obstacles[2].normal: must not be the zero vector",
        ),
        ("name = [", "<s>: invalid TOML"),
    ],
)
def test_bad_scene_names_line_and_field(text: str, needle: str) -> None:
    with pytest.raises(SceneFileError) as exc:
        parse_scene(text, ROBOT, source="<s>")
    assert needle in str(exc.value)


def test_unknown_scene_name() -> None:
    with pytest.raises(SceneFileError, match="not a built-in scene"):
        load_scene("nope", ROBOT)
