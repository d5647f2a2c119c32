"""Robot descriptions: the built-ins, the TOML contract, and one test per bad-input class."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from cathsense.robot import (
    BUILTIN_NAMES,
    DEFAULT_ROBOT,
    RobotFileError,
    load_robot,
    parse_robot,
    robot_to_dict,
)
from tests.tolerances import EXACT

# The contract file exactly as issue 2 prints it.
ISSUE_TOML = """\
name = "article-3unit"
[unit_defaults]              # every unit takes these unless its own table overrides them
length_mm = 40.0
backbone_diameter_mm = 1.0
backbone_inner_diameter_mm = 0.0
youngs_modulus_GPa = 60.0
poisson_ratio = 0.33
disks = 20
disk_diameter_mm = 7.0
disk_thickness_mm = 1.0
hole_radius_mm = 2.5
beta_max_deg = 90.0
[[units]]                    # one table per unit, base first; any unit_defaults key may be overridden
hole_offset_deg = 0.0
[[units]]
hole_offset_deg = 40.0
[[units]]
hole_offset_deg = 80.0
[cables]
diameter_mm = 0.3
youngs_modulus_GPa = 60.0
routed_length_mm = 150.0     # drum to base of unit 1
min_tension_N = 0.5
[actuation]
drum_radius_mm = 5.0
gear_ratio = 1.0
efficiency = 1.0
torque_constant_Nm_per_A = 0.0   # 0 = motors report torque directly
[gravity]                        # optional; omitted = no gravity
vector_m_s2 = [0.0, 0.0, -9.81]
linear_density_kg_m = 0.0
"""  # noqa: E501 (the contract text verbatim)


def _line_of(text: str, needle: str, occurrence: int = 1) -> int:
    """1-based line number of the ``occurrence``-th line starting with ``needle``."""
    hits = [n for n, line in enumerate(text.splitlines(), 1) if line.strip().startswith(needle)]
    return hits[occurrence - 1]


def _replace(text: str, old: str, new: str, occurrence: int = 1) -> str:
    """Replace the ``occurrence``-th line starting with ``old`` by ``new``."""
    lines = text.splitlines()
    n = _line_of(text, old, occurrence)
    lines[n - 1] = new
    return "\n".join(lines) + "\n"


def _load_bad(tmp_path: Path, text: str) -> tuple[str, Path]:
    path = tmp_path / "bad-robot.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(RobotFileError) as info:
        load_robot(path)
    return str(info.value), path


def _assert_names(message: str, path: Path, line: int, field: str) -> None:
    assert message.startswith(f"{path}:{line}: "), message
    assert field in message, message
    assert "\n" not in message


# --- the built-ins ------------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_builtins_load(name: str) -> None:
    robot = load_robot(name)
    assert robot.name == name
    assert robot.n_units == {"article-3unit": 3, "article-1unit": 1}[name]


def test_default_is_article_3unit() -> None:
    assert DEFAULT_ROBOT == "article-3unit"
    assert load_robot() == load_robot("article-3unit")


def test_article_3unit_is_exactly_the_issue_file() -> None:
    assert load_robot("article-3unit") == parse_robot(ISSUE_TOML)


def test_article_3unit_values_in_si() -> None:
    robot = load_robot("article-3unit")
    np.testing.assert_allclose(robot.lengths, [0.04, 0.04, 0.04], rtol=EXACT)
    np.testing.assert_allclose(
        [u.hole_offset for u in robot.units], np.radians([0.0, 40.0, 80.0]), rtol=EXACT
    )
    # cable j of unit i sits at hole_offset + (j − 1)·120°
    np.testing.assert_allclose(
        robot.hole_angles,
        np.radians([[0, 120, 240], [40, 160, 280], [80, 200, 320]]),
        rtol=EXACT,
    )
    u = robot.units[0]
    assert u.youngs_modulus == pytest.approx(60e9, rel=EXACT)
    assert u.hole_radius == pytest.approx(2.5e-3, rel=EXACT)
    assert u.disk_diameter == pytest.approx(7e-3, rel=EXACT)
    assert u.beta_max == pytest.approx(math.pi / 2, rel=EXACT)
    assert u.disks == 20
    # E·I of a 1 mm solid rod and G = E / (2(1 + ν))
    assert u.bending_stiffness == pytest.approx(60e9 * math.pi * 1e-12 / 64, rel=EXACT)
    assert u.shear_modulus == pytest.approx(60e9 / 2.66, rel=EXACT)
    assert robot.cables.routed_length == pytest.approx(0.15, rel=EXACT)
    assert robot.cables.min_tension == pytest.approx(0.5, rel=EXACT)
    assert robot.actuation.drum_radius == pytest.approx(5e-3, rel=EXACT)
    assert robot.gravity is not None
    assert robot.gravity.vector_m_s2 == (0.0, 0.0, -9.81)


def test_article_1unit_is_the_same_unit_alone() -> None:
    one, three = load_robot("article-1unit"), load_robot("article-3unit")
    assert one.units == three.units[:1]
    assert (one.cables, one.actuation, one.gravity) == (
        three.cables,
        three.actuation,
        three.gravity,
    )


def test_unit_overrides_defaults_and_offset_default(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "hole_offset_deg = 40.0", "length_mm = 30.0")
    robot = parse_robot(text)
    np.testing.assert_allclose(robot.lengths, [0.04, 0.03, 0.04], rtol=EXACT)
    # omitted offset: δ_i = (i − 1)·2π/(3N)
    assert robot.units[1].hole_offset == pytest.approx(2 * math.pi / 9, rel=EXACT)


def test_gravity_is_optional() -> None:
    text = ISSUE_TOML.split("[gravity]")[0]
    assert parse_robot(text).gravity is None


def test_robot_to_dict_round_trips_the_contract_values() -> None:
    d = robot_to_dict(load_robot())
    assert [u["hole_offset_deg"] for u in d["units"]] == pytest.approx([0.0, 40.0, 80.0])
    assert d["cables"]["routed_length_mm"] == pytest.approx(150.0)


def test_missing_robot_file_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(RobotFileError, match=re.escape(str(missing))):
        load_robot(missing)


# --- one test per bad-input class ---------------------------------------------------------


def test_missing_field(tmp_path: Path) -> None:
    lines = [ln for ln in ISSUE_TOML.splitlines() if not ln.startswith("length_mm")]
    text = "\n".join(lines) + "\n"
    msg, path = _load_bad(tmp_path, text)
    # reported at the first unit that lacks it
    _assert_names(msg, path, _line_of(text, "[[units]]"), "length_mm")
    assert "missing" in msg


def test_missing_field_in_cables(tmp_path: Path) -> None:
    lines = [ln for ln in ISSUE_TOML.splitlines() if not ln.startswith("min_tension_N")]
    text = "\n".join(lines) + "\n"
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "[cables]"), "min_tension_N")


def test_wrong_type(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "disk_diameter_mm", 'disk_diameter_mm = "7 mm"')
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "disk_diameter_mm"), "unit_defaults.disk_diameter_mm")
    assert "number" in msg


def test_wrong_type_integer_field(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "hole_offset_deg = 40.0", "disks = 20.5")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "disks = 20.5"), "units[2].disks")
    assert "integer" in msg


def test_non_positive_length(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "hole_offset_deg = 80.0", "length_mm = -1.0")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "length_mm = -1.0"), "units[3].length_mm")
    assert "> 0" in msg


def test_zero_length_in_defaults(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "length_mm", "length_mm = 0.0")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "length_mm"), "unit_defaults.length_mm")


def test_non_positive_modulus(tmp_path: Path) -> None:
    # the second youngs_modulus_GPa line is the cables' one
    text = _replace(ISSUE_TOML, "youngs_modulus_GPa", "youngs_modulus_GPa = 0.0", occurrence=2)
    msg, path = _load_bad(tmp_path, text)
    _assert_names(
        msg, path, _line_of(text, "youngs_modulus_GPa", occurrence=2), "cables.youngs_modulus_GPa"
    )


def test_non_positive_backbone_modulus(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "youngs_modulus_GPa", "youngs_modulus_GPa = -60.0")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "youngs_modulus_GPa"), "unit_defaults.youngs_modulus")


def test_hole_radius_outside_disk(tmp_path: Path) -> None:
    # 3.4 mm + half the 0.3 mm cable > 3.5 mm disk radius
    text = _replace(ISSUE_TOML, "hole_offset_deg = 40.0", "hole_radius_mm = 3.4")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "hole_radius_mm = 3.4"), "units[2].hole_radius_mm")
    assert "outside" in msg


def test_hole_radius_outside_disk_inherited_from_defaults(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "hole_radius_mm", "hole_radius_mm = 3.5")
    msg, path = _load_bad(tmp_path, text)
    # the line that set the value, not the [[units]] header that inherited it
    _assert_names(msg, path, _line_of(text, "hole_radius_mm"), "hole_radius_mm")
    assert "units[1]" in msg


def test_hole_radius_inside_backbone(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "hole_offset_deg = 0.0", "hole_radius_mm = 0.4")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "hole_radius_mm = 0.4"), "units[1].hole_radius_mm")


@pytest.mark.parametrize("value", ["0.0", "-10.0", "200.0"])
def test_joint_limit_out_of_range(tmp_path: Path, value: str) -> None:
    text = _replace(ISSUE_TOML, "hole_offset_deg = 80.0", f"beta_max_deg = {value}")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "beta_max_deg = " + value), "units[3].beta_max_deg")
    assert "joint limit" in msg


def test_unknown_key_typo(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "hole_offset_deg = 40.0", "hole_ofset_deg = 40.0")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "hole_ofset_deg"), "units[2].hole_ofset_deg")
    assert "unknown key" in msg


def test_unknown_table(tmp_path: Path) -> None:
    text = ISSUE_TOML.replace("[actuation]", "[actuaton]")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "[actuaton]"), "actuaton")
    assert "unknown key" in msg


def test_invalid_toml(tmp_path: Path) -> None:
    text = _replace(ISSUE_TOML, "gear_ratio", "gear_ratio = = 1.0")
    msg, path = _load_bad(tmp_path, text)
    _assert_names(msg, path, _line_of(text, "gear_ratio"), "invalid TOML")


# --- the drive (issue 16) -----------------------------------------------------------------


def test_drive_fields_and_defaults(tmp_path: Path) -> None:
    r = load_robot()
    assert r.drive.rotor_inertia_kg_m2 == 2e-6 and r.drive.viscous_Nm_s_per_rad == 1e-4
    assert r.drive.coulomb_Nm == 5e-4 and r.drive.relative_std == 0.2
    # a file without [drive] gets the same defaults (the contract file has none)
    assert parse_robot(ISSUE_TOML).drive == r.drive
    text = ISSUE_TOML + (
        "[drive]\nrotor_inertia_kg_m2 = 3e-6\nviscous_friction_Nm_s_per_rad = 0.0\n"
        "coulomb_friction_Nm = 1e-3\n"
    )
    d = parse_robot(text).drive
    assert (d.rotor_inertia_kg_m2, d.viscous_Nm_s_per_rad, d.coulomb_Nm) == (3e-6, 0.0, 1e-3)
    assert robot_to_dict(parse_robot(text))["drive"]["coulomb_friction_Nm"] == 1e-3


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ("rotor_inertia_kg_m2 = 0.0", "drive.rotor_inertia_kg_m2"),
        ("viscous_friction_Nm_s_per_rad = -1e-4", "drive.viscous_friction_Nm_s_per_rad"),
        ("coulomb_friction_Nm = 'high'", "drive.coulomb_friction_Nm"),
        ("inertia = 1e-6", "inertia"),
    ],
)
def test_bad_drive_field_names_file_line_field(tmp_path: Path, line: str, field: str) -> None:
    good = [
        "rotor_inertia_kg_m2 = 2e-6",
        "viscous_friction_Nm_s_per_rad = 1e-4",
        "coulomb_friction_Nm = 5e-4",
    ]
    key = line.split(" ")[0]
    body = [line if g.startswith(key) else g for g in good]
    if key not in {g.split(" ")[0] for g in good}:
        body.append(line)
    text = ISSUE_TOML + "[drive]\n" + "\n".join(body) + "\n"
    message, path = _load_bad(tmp_path, text)
    _assert_names(message, path, _line_of(text, key), field)


def test_missing_drive_field(tmp_path: Path) -> None:
    text = ISSUE_TOML + "[drive]\nrotor_inertia_kg_m2 = 2e-6\ncoulomb_friction_Nm = 5e-4\n"
    message, path = _load_bad(tmp_path, text)
    assert "viscous_friction_Nm_s_per_rad" in message and str(path) in message
