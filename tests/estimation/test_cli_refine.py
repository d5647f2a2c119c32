"""`cathsense estimate --refine rod`: the rod-model refinement on the command line.

The log comes from the reference simulator with the cable lengths held (as a
position-controlled robot holds them): a 1-unit robot at q = (45°, 45°), a few free
samples, then pure moments in the unit's bending plane at its end disk. A moment in
the bending plane twists the backbone, which the linear (non-twisting) estimator
misreads by 6–9 % here; the rod model, which models the twist, recovers it.
"""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from cathsense.estimation.logcsv import input_columns, output_columns
from cathsense.kinematics import forward
from cathsense.render.policy import RENDER_COLUMNS
from cathsense.reproduce.holds import solve_cables_held
from cathsense.robot import load_robot
from cathsense.sim import PointLoad, SimOptions, Simulator

Vec = NDArray[np.float64]
Log = tuple[Path, list[Vec | None]]
Rows = list[dict[str, str]]
Run = tuple[Rows, dict[str, Any]]

ROBOT = "article-1unit"
R1 = load_robot(ROBOT)
Q = np.radians([[45.0, 45.0]])
N_FREE = 4  # free rows, used as the tare
# applied moments (N·mm) of the loaded rows; with the estimator's debounce of 2 the
# first loaded row is not yet reported in contact
MAGS_NMM = [35.0, 35.0, 40.0, 45.0, 50.0, 35.0, 35.0]
FIRST_CONTACT = N_FREE + 1
# The rod model against the reference (a different rod formulation, 8 elements per
# unit): PHYSICS.md-level agreement is ~0.05 % here; 1 % is the brief's acceptance bound.
ROD_REL = 0.01
# The non-twisting linear model's error at 35–50 N·mm in the bending plane is 6.4–9.3 %.
LINEAR_MIN_REL = 0.05


def _plane_dir() -> Vec:
    """Unit moment direction ⊥ z_0 in the bending plane (reproduce.checks._moment_dirs)."""
    R = forward(R1, Q)[0, :3, :3]
    a = Q[0, 0]
    return R @ np.array([math.cos(a), math.sin(a), 0.0])


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Log:
    """(input CSV path, applied moment (3,) N·m per row or None for free rows)."""
    sim = Simulator(R1, SimOptions())
    d = _plane_dir()
    free = solve_cables_held(sim, Q).tensions_N
    applied: list[Vec | None] = [None] * N_FREE + [m * 1e-3 * d for m in MAGS_NMM]
    path = tmp_path_factory.mktemp("refine") / "log.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(input_columns(1))
        for k, N in enumerate(applied):
            if N is None:
                T = free
            else:
                T = solve_cables_held(sim, Q, (PointLoad(0, 1.0, moment=N),)).tensions_N
            w.writerow([k * 0.001, *Q.reshape(-1), *T.reshape(-1)])
    return path, applied


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cathsense.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _estimate(log: Log, tmp_path: Path, *extra: str) -> Run:
    path, _ = log
    out = tmp_path / f"est{len(list(tmp_path.iterdir()))}.csv"
    res = _run(
        "estimate", "--robot", ROBOT, "--in", str(path), "--out", str(out),
        "--baseline", "tare", "--tare-rows", str(N_FREE), *extra,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    with out.open() as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == [*output_columns(1), *RENDER_COLUMNS, "torque_kind"]
        rows = list(reader)
    return rows, json.loads(res.stdout)


def _torque(row: dict[str, str]) -> Vec:
    return np.array([float(row[f"torque_base_{a}_Nm"]) for a in "xyz"])


def _rel(row: dict[str, str], N: Vec | None) -> float:
    assert N is not None
    return float(np.linalg.norm(_torque(row) - N) / np.linalg.norm(N))


@pytest.fixture(scope="module")
def linear(log: Log, tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _estimate(log, tmp_path_factory.mktemp("linear"))


@pytest.fixture(scope="module")
def refined(log: Log, tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _estimate(log, tmp_path_factory.mktemp("rod"), "--refine", "rod")


def test_contact_rows_as_expected(log: Log, linear: Run, refined: Run) -> None:
    _, applied = log
    for rows, _ in (linear, refined):
        units = [r["contact_unit"] for r in rows]
        assert units == ["0"] * FIRST_CONTACT + ["1"] * (len(applied) - FIRST_CONTACT)
        assert all(r["valid"] == "1" for r in rows)


def test_refine_rod_recovers_the_moment(log: Log, linear: Run, refined: Run) -> None:
    """Refined torque within 1 % of the applied moment; the linear one off by > 5 %."""
    _, applied = log
    for k in range(FIRST_CONTACT, len(applied)):
        assert _rel(refined[0][k], applied[k]) < ROD_REL, k
        assert _rel(linear[0][k], applied[k]) > LINEAR_MIN_REL, k


def test_refine_keeps_everything_else(log: Log, linear: Run, refined: Run) -> None:
    """Same columns and rows; free rows and every row's dM are the linear estimator's."""
    lin_rows, ref_rows = linear[0], refined[0]
    assert len(lin_rows) == len(ref_rows)
    dm_cols = [c for c in output_columns(1) if c.startswith("dM_")]
    for k, (a, b) in enumerate(zip(lin_rows, ref_rows, strict=True)):
        assert [a[c] for c in dm_cols] == [b[c] for c in dm_cols], k
        if k < FIRST_CONTACT:
            assert a == b, k
        else:
            # contact on unit 1: the force and point are not observable, left empty
            assert b["observable"] == "0" and b["force_base_x_N"] == "", k
    assert "refine" not in linear[1]
    n_contact = len(lin_rows) - FIRST_CONTACT
    assert refined[1]["refine"] == {
        "model": "rod",
        "every": 1,
        "refined_rows": n_contact,
        "failed_rows": 0,
    }


def test_refine_every_holds_the_last_refined_values(log: Log, refined: Run, tmp_path: Path) -> None:
    """--refine-every 3: in-contact rows 0, 3, 6 refined, the ones between hold them."""
    _, applied = log
    rows, summary = _estimate(log, tmp_path, "--refine", "rod", "--refine-every", "3")
    n_contact = len(applied) - FIRST_CONTACT
    assert summary["refine"]["refined_rows"] == math.ceil(n_contact / 3)
    torque_cols = ["torque_base_x_Nm", "torque_base_y_Nm", "torque_base_z_Nm"]
    torque_cols += ["torque_local_x_Nm", "torque_local_y_Nm"]
    for j in range(n_contact):
        k = FIRST_CONTACT + j
        src = FIRST_CONTACT + 3 * (j // 3)  # the row whose refinement is held
        assert [rows[k][c] for c in torque_cols] == [refined[0][src][c] for c in torque_cols]
        assert rows[k]["dM_u1_x_Nm"] == refined[0][k]["dM_u1_x_Nm"]  # the sample's own
    # the loads differ from row to row, so a held row is not its own refinement
    assert _rel(rows[FIRST_CONTACT + 1], applied[FIRST_CONTACT + 1]) > ROD_REL


def test_refine_every_bad_value_named(log: Log, tmp_path: Path) -> None:
    path, _ = log
    res = _run(
        "estimate", "--robot", ROBOT, "--in", str(path), "--out", str(tmp_path / "o.csv"),
        "--refine", "rod", "--refine-every", "0",
    )  # fmt: skip
    assert res.returncode != 0
    assert "--refine-every" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.csv").exists()


def test_refine_every_needs_refine_rod(log: Log, tmp_path: Path) -> None:
    path, _ = log
    res = _run(
        "estimate", "--robot", ROBOT, "--in", str(path), "--out", str(tmp_path / "o.csv"),
        "--refine-every", "2",
    )  # fmt: skip
    assert res.returncode != 0
    assert "--refine-every" in res.stderr and "--refine rod" in res.stderr
