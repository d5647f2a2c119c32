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
from tests.cli_run import run_in_process

R3 = load_robot("article-3unit")
Q = np.array([[0.0, 0.4], [0.0, 0.6], [0.0, 0.3]])


def _run_process(*args):
    """The command in its own process (the exit code and streams a shell sees)."""
    return subprocess.run(
        [sys.executable, "-m", "cathsense.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


_run = run_in_process  # the command in this process (test_missing_column_named: a process)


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


def _bad(tmp_path, mutate, run=_run):
    log = tmp_path / "log.csv"
    _write_log(log)
    lines = log.read_text().splitlines()
    lines = mutate(lines)
    log.write_text("\n".join(lines) + "\n")
    return run("estimate", "--in", str(log), "--out", str(tmp_path / "o.csv"))


def test_missing_column_named(tmp_path):
    def drop(lines):
        rows = [line.split(",") for line in lines]
        k = rows[0].index("tension_u2_c3_N")
        return [",".join(r[:k] + r[k + 1 :]) for r in rows]

    res = _bad(tmp_path, drop, run=_run_process)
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


# --- bad input: each class exits 2 on one line naming line and column, writes no output ---


def _in_process(capsys, *args):
    from cathsense.cli.main import main

    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _estimate_mutated(tmp_path, capsys, mutate, *extra):
    """Write the 20-row log, apply ``mutate`` to its cells (a list of rows), run estimate."""
    log, out = tmp_path / "log.csv", tmp_path / "o.csv"
    _write_log(log)
    rows = [line.split(",") for line in log.read_text().splitlines()]
    mutate(rows)
    log.write_text("\n".join(",".join(r) for r in rows) + "\n")
    code, stdout, err = _in_process(capsys, "estimate", "--in", str(log), "--out", str(out), *extra)
    return code, stdout, err, log, out


def _assert_input_error(code, stdout, err, out, *needles):
    assert code == 2, err
    assert stdout == "" and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not out.exists()


def _col(rows, name):
    return rows[0].index(name)


def test_short_row_names_line_and_first_missing_column(tmp_path, capsys):
    def cut(rows):
        rows[6] = rows[6][:-2]  # line 7 lost its last two cells

    code, stdout, err, log, out = _estimate_mutated(tmp_path, capsys, cut)
    _assert_input_error(
        code, stdout, err, out, f"{log}: line 7 (row 6), column 'tension_u3_c2_N': missing",
        "the row has 14 cells, the header 16",
    )  # fmt: skip


def test_long_row_names_line(tmp_path, capsys):
    def add(rows):
        rows[3].append("1.0")

    code, stdout, err, log, out = _estimate_mutated(tmp_path, capsys, add)
    _assert_input_error(
        code, stdout, err, out, f"{log}: line 4 (row 3): 17 cells, the header has 16"
    )


@pytest.mark.parametrize(
    ("cell", "what"),
    [("", "empty"), ("nan", "not a finite time: 'nan'"), ("inf", "not a finite time: 'inf'")],
)
def test_time_must_be_a_finite_number(tmp_path, capsys, cell, what):
    def poke(rows):
        rows[5][_col(rows, "t_s")] = cell

    code, stdout, err, log, out = _estimate_mutated(tmp_path, capsys, poke)
    _assert_input_error(code, stdout, err, out, f"{log}: line 6 (row 5), column 't_s': {what}")


def test_time_going_backwards(tmp_path, capsys):
    def swap(rows):
        rows[8][0], rows[9][0] = rows[9][0], rows[8][0]

    code, stdout, err, log, out = _estimate_mutated(tmp_path, capsys, swap)
    _assert_input_error(
        code, stdout, err, out,
        f"{log}: line 10 (row 9), column 't_s': time goes backwards",
        "(0.007 s after 0.008 s on line 9)",
    )  # fmt: skip


@pytest.mark.parametrize(
    ("cell", "what"), [("inf", "not finite (inf)"), ("-0.5", "negative tension (-0.5 N)")]
)
def test_unusable_tension_is_an_invalid_sample_held_and_named(tmp_path, capsys, cell, what):
    """inf or negative tension: the estimator's check_sample policy, the same as the live loop."""

    def poke(rows):
        rows[12][_col(rows, "tension_u2_c1_N")] = cell

    code, stdout, err, log, out = _estimate_mutated(tmp_path, capsys, poke)
    assert code == 0, err
    lines = err.strip().splitlines()
    assert lines == [
        f"warning: {log}: line 13 (row 12), column 'tension_u2_c1_N': {what}: 1 of 20 samples "
        "invalid, the estimate is held over them"
    ]
    rows = list(csv.DictReader(out.open()))
    assert [r["valid"] for r in rows].count("0") == 1 and rows[11]["valid"] == "0"
    assert rows[11]["torque_base_x_Nm"] == rows[10]["torque_base_x_Nm"]  # held
    import json

    assert json.loads(stdout)["invalid_rows"] == 1


def test_every_row_invalid_is_an_error(tmp_path, capsys):
    def blank(rows):
        for r in rows[1:]:
            r[_col(rows, "beta_u1_rad")] = "2.0"  # 115°, beyond the 90° joint limit

    code, stdout, err, log, out = _estimate_mutated(tmp_path, capsys, blank)
    _assert_input_error(
        code, stdout, err, out,
        f"{log}: line 2 (row 1), column 'beta_u1_rad': beta 114.592 deg outside [0, 90.000] deg",
        "every one of the 20 samples is invalid",
    )  # fmt: skip


def _free_log(path, rows=60, seed=5):
    """A contact-free sweep with a 3 % stiffness error, every unit bent, random planes."""
    rng = np.random.default_rng(seed)
    model = QuasiStaticModel(R3)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(input_columns(3))
        for k in range(rows):
            q = np.stack([rng.uniform(-np.pi, np.pi, 3), rng.uniform(0.05, 1.2, 3)], -1)
            w.writerow([k * 0.01, *q.reshape(-1), *(model.tensions(q) * 1.03).reshape(-1)])


def test_calibration_file_implies_the_baseline_or_is_refused(tmp_path, capsys):
    free = tmp_path / "free.csv"
    _free_log(free)
    cal = tmp_path / "cal.json"
    assert _in_process(capsys, "calibrate", "--in", str(free), "--out", str(cal))[0] == 0
    base = ("estimate", "--in", str(free), "--calibration", str(cal), "--out")
    implied, explicit = tmp_path / "implied.csv", tmp_path / "explicit.csv"
    assert _in_process(capsys, *base, str(implied))[0] == 0
    assert _in_process(capsys, *base, str(explicit), "--baseline", "calibrated")[0] == 0
    assert implied.read_text() == explicit.read_text()
    default = tmp_path / "model.csv"
    assert _in_process(capsys, "estimate", "--in", str(free), "--out", str(default))[0] == 0
    assert implied.read_text() != default.read_text()  # the file was used, not ignored
    refused = tmp_path / "refused.csv"
    code, stdout, err = _in_process(capsys, *base, str(refused), "--baseline", "tare")
    _assert_input_error(
        code, stdout, err, refused, "--calibration: only with --baseline calibrated (got tare)"
    )
    missing = tmp_path / "missing.csv"
    code, stdout, err = _in_process(
        capsys, "estimate", "--in", str(free), "--out", str(missing),
        "--calibration", str(tmp_path / "nope.json"),
    )  # fmt: skip
    _assert_input_error(code, stdout, err, missing, "--calibration", "nope.json", "does not exist")


def test_calibrate_skips_invalid_samples_and_says_so(tmp_path, capsys):
    import json

    log = tmp_path / "free.csv"
    _free_log(log)
    rows = [line.split(",") for line in log.read_text().splitlines()]
    rows[3][_col(rows, "tension_u1_c3_N")] = "-1.0"
    log.write_text("\n".join(",".join(r) for r in rows) + "\n")
    code, stdout, err = _in_process(
        capsys, "calibrate", "--in", str(log), "--out", str(tmp_path / "c.json")
    )
    assert code == 0, err
    assert err.startswith(
        f"warning: {log}: line 4 (row 3), column 'tension_u1_c3_N': negative tension (-1.0 N): "
        "1 of 60 samples invalid"
    ), err
    assert json.loads(stdout)["samples"] == 59
