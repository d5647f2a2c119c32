"""`cathsense estimate` and `cathsense calibrate`: the CSV contract and its bad-input classes."""

import csv
import subprocess
import sys

import numpy as np
import pytest

from cathsense.estimation.logcsv import input_columns, output_columns
from cathsense.kinematics import forward, motor_angles
from cathsense.render.policy import RENDER_COLUMNS
from cathsense.robot import load_robot
from cathsense.statics import PointLoad, QuasiStaticModel, motor_torques_from_tensions

R3 = load_robot("article-3unit")
Q = np.array([[0.0, 0.4], [0.0, 0.6], [0.0, 0.3]])


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "cathsense.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _write_log(path, joints=True, tensions=True, rows=20, contact_from=10):
    model = QuasiStaticModel(R3)
    frames = forward(R3, Q)
    N = 0.03 * frames[2, :3, 1]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(input_columns(3, joints, tensions))
        for k in range(rows):
            T = model.tensions(Q, [PointLoad(2, 1.0, moment=N)] if k >= contact_from else [])
            a = Q.reshape(-1) if joints else motor_angles(R3, Q, T).reshape(-1)
            b = T.reshape(-1) if tensions else motor_torques_from_tensions(R3, T).reshape(-1)
            w.writerow([k * 0.001, *a, *b])


@pytest.mark.parametrize("joints,tensions", [(True, True), (False, False)])
@pytest.mark.parametrize("baseline", ["model", "tare"])
def test_estimate_end_to_end(tmp_path, joints, tensions, baseline):
    log, out = tmp_path / "log.csv", tmp_path / "est.csv"
    _write_log(log, joints, tensions)
    res = _run(
        "estimate", "--in", str(log), "--out", str(out), "--baseline", baseline, "--tare-rows", "5"
    )
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0].keys()) == [*output_columns(3), *RENDER_COLUMNS, "torque_kind"]
    assert rows[0]["torque_kind"] == "none" and rows[-1]["torque_kind"] == "observable"
    assert all(r["contact_unit"] == "0" for r in rows[:10])
    assert all(r["contact_unit"] == "3" for r in rows[12:])
    # planar moment about the bending axis at unit 3's end: the estimate is the applied 30 N·mm
    tau = np.array([float(rows[-1][f"torque_base_{a}_Nm"]) for a in "xyz"])
    frames = forward(R3, Q)
    np.testing.assert_allclose(tau, 0.03 * frames[2, :3, 1], atol=1e-6)
    assert rows[-1]["observable"] == "1"


def _bad(tmp_path, mutate):
    log = tmp_path / "log.csv"
    _write_log(log)
    lines = log.read_text().splitlines()
    lines = mutate(lines)
    log.write_text("\n".join(lines) + "\n")
    return _run("estimate", "--in", str(log), "--out", str(tmp_path / "o.csv"))


def test_missing_column_named(tmp_path):
    def drop(lines):
        rows = [line.split(",") for line in lines]
        k = rows[0].index("tension_u2_c3_N")
        return [",".join(r[:k] + r[k + 1 :]) for r in rows]

    res = _bad(tmp_path, drop)
    assert res.returncode != 0 and "tension_u2_c3_N" in res.stderr and "Traceback" not in res.stderr


def test_non_numeric_cell_names_row_and_column(tmp_path):
    def poke(lines):
        rows = [line.split(",") for line in lines]
        rows[4][rows[0].index("beta_u2_rad")] = "abc"
        return [",".join(r) for r in rows]

    res = _bad(tmp_path, poke)
    assert res.returncode != 0
    assert "line 5" in res.stderr and "beta_u2_rad" in res.stderr and "'abc'" in res.stderr


def test_wrong_unit_count(tmp_path):
    log = tmp_path / "log.csv"
    _write_log(log)
    res = _run(
        "estimate", "--robot", "article-1unit", "--in", str(log), "--out", str(tmp_path / "o.csv")
    )
    assert res.returncode != 0 and "unit count" in res.stderr and "Traceback" not in res.stderr


def test_empty_cells_are_invalid_rows_not_crashes(tmp_path):
    def blank(lines):
        rows = [line.split(",") for line in lines]
        rows[3][5] = ""
        return [",".join(r) for r in rows]

    res = _bad(tmp_path, blank)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((tmp_path / "o.csv").open()))
    assert rows[2]["valid"] == "0"


def test_calibrate_and_use(tmp_path):
    rng = np.random.default_rng(3)
    model = QuasiStaticModel(R3)
    log = tmp_path / "free.csv"
    with log.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(input_columns(3))
        for k in range(80):
            q = np.stack([rng.uniform(-np.pi, np.pi, 3), rng.uniform(0.05, 1.2, 3)], -1)
            T = model.tensions(q) * 1.03  # a 3 % stiffness error the calibration must absorb
            w.writerow([k * 0.01, *q.reshape(-1), *T.reshape(-1)])
    cal = tmp_path / "cal.json"
    res = _run("calibrate", "--in", str(log), "--out", str(cal))
    assert res.returncode == 0, res.stderr
    res = _run(
        "estimate",
        "--in",
        str(log),
        "--out",
        str(tmp_path / "e.csv"),
        "--baseline",
        "calibrated",
        "--calibration",
        str(cal),
    )
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((tmp_path / "e.csv").open()))
    dM = np.array([[float(r[f"dM_u{i}_{a}_Nm"]) for i in (1, 2, 3) for a in "xy"] for r in rows])
    res_model = _run("estimate", "--in", str(log), "--out", str(tmp_path / "m.csv"))
    rows_m = list(csv.DictReader((tmp_path / "m.csv").open()))
    dM_m = np.array(
        [[float(r[f"dM_u{i}_{a}_Nm"]) for i in (1, 2, 3) for a in "xy"] for r in rows_m]
    )
    assert res_model.returncode == 0
    assert np.abs(dM).max() < 0.2 * np.abs(dM_m).max()


def test_calibrate_refuses_unexciting_sweep(tmp_path):
    log = tmp_path / "free.csv"
    model = QuasiStaticModel(R3)
    with log.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(input_columns(3))
        for k in range(80):
            q = np.array(
                [[0.0, 0.01 * k], [0.0, 0.01 * k], [0.0, 0.01 * k]]
            )  # one plane, units locked
            w.writerow([k, *q.reshape(-1), *model.tensions(q).reshape(-1)])
    res = _run("calibrate", "--in", str(log), "--out", str(tmp_path / "c.json"))
    assert res.returncode != 0 and "excite" in res.stderr


@pytest.mark.parametrize("model", ["cc-base", "cosserat"])
def test_estimate_model_option(tmp_path, model):
    """A planar moment about the bending axis is exact in every observation model."""
    log, out = tmp_path / "log.csv", tmp_path / "est.csv"
    _write_log(log)
    res = _run("estimate", "--in", str(log), "--out", str(out), "--model", model, "--no-point")
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(out.open()))
    assert rows[-1]["contact_unit"] == "3"
    tau = np.array([float(rows[-1][f"torque_base_{a}_Nm"]) for a in "xyz"])
    np.testing.assert_allclose(tau, 0.03 * forward(R3, Q)[2, :3, 1], atol=1e-6)
