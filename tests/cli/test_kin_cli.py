"""CLI contracts of fk, ik, cables, plot shape, run and robot show; bad arguments."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cathsense.cli.main import main
from cathsense.kinematics import cable_pulls, forward, joints_from_pulls, motor_angles
from cathsense.robot import load_robot
from tests.tolerances import EXACT, IK_POS_M

ROBOT3 = load_robot("article-3unit")
L = ROBOT3.units[0].length
Q_DEG = "10,30;100,20;-150,45"
Q_RAD = np.radians([[10, 30], [100, 20], [-150, 45]])


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """Run ``cathsense args...`` in-process; returns (exit code, stdout, stderr)."""
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> Any:
    code, out, err = run_cli(capsys, *args)
    assert code == 0, err
    return json.loads(out)


def assert_one_line_error(code: int, out: str, err: str, *needles: str) -> None:
    assert code != 0
    assert out == ""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    for needle in needles:
        assert needle in lines[0], lines[0]


# --- fk ------------------------------------------------------------------------------------


def test_fk_json_shape_and_values(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "fk", "--q", Q_DEG, "--deg")
    assert set(data) == {"frames", "tip"}
    assert len(data["frames"]) == 3
    T = forward(ROBOT3, Q_RAD)
    for frame, T_0_i in zip(data["frames"], T[1:], strict=True):
        assert set(frame) == {"position_m", "rotation"}
        np.testing.assert_allclose(frame["position_m"], T_0_i[:3, 3], atol=EXACT)
        np.testing.assert_allclose(frame["rotation"], T_0_i[:3, :3], atol=EXACT)
    assert data["tip"] == data["frames"][-1]


def test_fk_radians_by_default(capsys: pytest.CaptureFixture[str]) -> None:
    q_text = ";".join(f"{float(a)!r},{float(b)!r}" for a, b in Q_RAD)
    rad = run_json(capsys, "fk", "--q", q_text)
    deg = run_json(capsys, "fk", "--q", Q_DEG, "--deg")
    np.testing.assert_allclose(rad["tip"]["position_m"], deg["tip"]["position_m"], atol=EXACT)


def test_fk_quarter_circle_single_unit(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "fk", "--robot", "article-1unit", "--q", "0,90", "--deg")
    np.testing.assert_allclose(
        data["tip"]["position_m"], [2 * L / math.pi, 0.0, 2 * L / math.pi], atol=EXACT
    )
    np.testing.assert_allclose(np.array(data["tip"]["rotation"])[:, 2], [1, 0, 0], atol=EXACT)


# --- ik ------------------------------------------------------------------------------------


def test_ik_json_shape_and_reaches(capsys: pytest.CaptureFixture[str]) -> None:
    target = forward(ROBOT3, Q_RAD)[-1, :3, 3]
    data = run_json(capsys, "ik", "--target-m", ",".join(repr(float(x)) for x in target))
    assert set(data) == {"q", "reached", "residual_m"}
    assert data["reached"] is True
    assert isinstance(data["residual_m"], float)
    q = np.array(data["q"])
    assert q.shape == (3, 2)
    assert np.linalg.norm(forward(ROBOT3, q)[-1, :3, 3] - target) <= IK_POS_M


def test_ik_deg_outputs_degrees(capsys: pytest.CaptureFixture[str]) -> None:
    target = "0.03,0.01,0.1"
    rad = np.array(run_json(capsys, "ik", "--target-m", target)["q"])
    deg = np.array(run_json(capsys, "ik", "--target-m", target, "--deg")["q"])
    np.testing.assert_allclose(deg, np.degrees(rad), atol=1e-9)


def test_ik_with_direction(capsys: pytest.CaptureFixture[str]) -> None:
    T = forward(ROBOT3, Q_RAD)[-1]
    data = run_json(
        capsys,
        "ik",
        "--target-m",
        ",".join(repr(float(x)) for x in T[:3, 3]),
        "--direction",
        ",".join(repr(float(x)) for x in T[:3, 2]),
    )
    assert data["reached"] is True
    T_ik = forward(ROBOT3, np.array(data["q"]))[-1]
    assert np.linalg.norm(T_ik[:3, 2] - T[:3, 2]) <= 1e-5


def test_ik_unreachable_exits_2_with_the_closest_q(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capsys, "ik", "--target-m", "0,0,0.2")
    assert code == 2
    data = json.loads(out)  # the JSON contract holds: the closest q, reached false
    assert data["reached"] is False
    assert data["residual_m"] == pytest.approx(0.2 - ROBOT3.total_length, abs=IK_POS_M)
    assert np.array(data["q"]).shape == (3, 2)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --target-m: not reached"), err
    assert f"{data['residual_m'] * 1e3:.3f} mm" in lines[0]


def test_cables_from_pull_beyond_the_joint_limit(capsys: pytest.CaptureFixture[str]) -> None:
    q = np.radians([[0.0, 30.0], [0.0, 95.0], [0.0, 30.0]])  # unit 2 past its 90° limit
    assert q[1, 1] > ROBOT3.beta_max[1]
    text = ";".join(",".join(repr(float(x)) for x in row) for row in cable_pulls(ROBOT3, q))
    code, out, err = run_cli(capsys, "cables", "--from-pull", text)
    assert_one_line_error(code, out, err, "--from-pull: row 2 (unit 2)", "95.000 deg", "90.000")
    assert code == 2


# --- cables --------------------------------------------------------------------------------


def test_cables_json_shape_and_values(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "cables", "--q", Q_DEG, "--deg")
    assert set(data) == {"pull_m", "motor_rad"}
    np.testing.assert_allclose(data["pull_m"], cable_pulls(ROBOT3, Q_RAD), atol=EXACT)
    np.testing.assert_allclose(data["motor_rad"], motor_angles(ROBOT3, Q_RAD), atol=EXACT)
    assert np.array(data["pull_m"]).shape == (3, 3)


def test_cables_from_pull_inverts(capsys: pytest.CaptureFixture[str]) -> None:
    s = cable_pulls(ROBOT3, Q_RAD)
    text = ";".join(",".join(repr(float(x)) for x in row) for row in s)
    data = run_json(capsys, "cables", "--from-pull", text, "--deg")
    assert set(data) == {"q", "common_mode_m"}
    np.testing.assert_allclose(np.radians(data["q"]), Q_RAD, atol=1e-10)
    np.testing.assert_allclose(data["common_mode_m"], 0.0, atol=EXACT)
    assert len(data["common_mode_m"]) == 3
    rad = run_json(capsys, "cables", "--from-pull", text)
    np.testing.assert_allclose(rad["q"], joints_from_pulls(ROBOT3, s), atol=EXACT)


# --- robot files ---------------------------------------------------------------------------


def _write_two_unit_robot(tmp_path: Path) -> Path:
    text = (
        resources.files("cathsense.robot")
        .joinpath("builtin", "article-3unit.toml")
        .read_text(encoding="utf-8")
    )
    # two unit tables, the second 30 mm long
    for old, new in (
        ('name = "article-3unit"', 'name = "two-unit"'),
        ("hole_offset_deg = 40.0", "length_mm = 30.0"),
        ("[[units]]\nhole_offset_deg = 80.0\n", ""),
    ):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "two.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_robot_path_option(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = _write_two_unit_robot(tmp_path)
    shown = run_json(capsys, "robot", "show", "--robot", str(path))
    assert shown["name"] == "two-unit"
    assert [u["length_mm"] for u in shown["units"]] == pytest.approx([40.0, 30.0])
    data = run_json(capsys, "fk", "--robot", str(path), "--q", "0,0;0,0")
    np.testing.assert_allclose(data["tip"]["position_m"], [0, 0, 0.07], atol=EXACT)
    assert len(run_json(capsys, "cables", "--robot", str(path), "--q", "0,0.1;0,0")["pull_m"]) == 2


# --- plot and run --------------------------------------------------------------------------


def test_plot_shape_writes_png(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "shape.png"
    code, stdout, err = run_cli(capsys, "plot", "shape", "--q", Q_DEG, "--deg", "--out", str(out))
    assert code == 0, err
    assert stdout.strip() == str(out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000  # a real picture, not an empty canvas


def test_run_describes_robot_and_writes_picture(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, "run")
    assert code == 0, err
    assert "article-3unit" in out
    assert out.count("unit ") >= 3
    assert "cathsense-robot.png" in out
    assert (tmp_path / "cathsense-robot.png").read_bytes()[:4] == b"\x89PNG"
    other = tmp_path / "one.png"
    code, out, err = run_cli(capsys, "run", "--robot", "article-1unit", "--out", str(other))
    assert code == 0, err
    assert str(other) in out and other.is_file()


# --- bad arguments: one line, non-zero, no traceback ---------------------------------------


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (("fk", "--q", "0,10;0,10", "--deg"), ("--q", "2 units", "3")),
        (("fk", "--q", "0,x;0,10;0,10"), ("--q", "not a list of numbers")),
        (("fk", "--q", "0,95;0,10;0,10", "--deg"), ("--q", "unit 1", "beta")),
        (("fk", "--q", "0,-5;0,10;0,10", "--deg"), ("--q", "beta")),
        (("fk", "--q", "0,10,3;0,10;0,10"), ("--q", "3 values")),
        (("fk", "--q", "0,nan;0,0;0,0"), ("--q", "non-finite")),
        (("fk",), ("--q",)),
        (("fk", "--robot", "no-such-robot.toml", "--q", "0,0;0,0;0,0"), ("no-such-robot.toml",)),
        (("ik", "--target-m", "0,0"), ("--target-m", "2 values")),
        (("ik", "--target-m", "a,b,c"), ("--target-m",)),
        (("ik", "--target-m", "0,0,0.1", "--direction", "0,0,0"), ("--direction",)),
        (("ik",), ("--target-m",)),
        (("cables",), ("--q", "--from-pull")),
        (("cables", "--q", "0,0;0,0;0,0", "--from-pull", "0,0,0;0,0,0;0,0,0"), ("exactly one",)),
        (("cables", "--from-pull", "0,0,0;0,0,0"), ("--from-pull", "2 units")),
        (("cables", "--q", "0,100;0,0;0,0", "--deg"), ("beta",)),
        (("plot", "shape", "--q", "0,0;0,0;0,0", "--out", "/no/such/dir/x.png"), ("--out",)),
        (("plot", "shape", "--q", "0,0;0,0;0,0", "--out", "x.txt"), ("--out", ".png")),
        (("fk", "--bogus"), ("--bogus",)),
    ],
)
def test_bad_arguments(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...], needles: tuple[str, ...]
) -> None:
    assert_one_line_error(*run_cli(capsys, *args), *needles)


def test_bad_robot_file_names_file_line_field(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = _write_two_unit_robot(tmp_path)
    text = path.read_text(encoding="utf-8").replace("length_mm = 30.0", "length_mm = -30.0")
    path.write_text(text, encoding="utf-8")
    line = next(n for n, ln in enumerate(text.splitlines(), 1) if ln.startswith("length_mm = -30"))
    code, out, err = run_cli(capsys, "fk", "--robot", str(path), "--q", "0,0;0,0")
    assert_one_line_error(code, out, err, f"{path}:{line}:", "units[2].length_mm")


def test_console_script_has_no_traceback(tmp_path: Path) -> None:
    """Through the real entry point, as another tool would call it."""
    exe = Path(sys.executable).with_name("cathsense")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "cathsense.cli.main"]
    bad = subprocess.run(
        [*cmd, "fk", "--q", "0,10"], capture_output=True, text=True, timeout=120, check=False
    )
    assert bad.returncode != 0
    assert "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    good = subprocess.run(
        [*cmd, "fk", "--q", "0,0;0,0;0,0"], capture_output=True, text=True, timeout=120, check=True
    )
    np.testing.assert_allclose(json.loads(good.stdout)["tip"]["position_m"], [0, 0, 3 * L])
