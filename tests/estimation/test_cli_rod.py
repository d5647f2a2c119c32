"""`cathsense estimate` (default --model rod) against --model cc-mean on the command line.

The log comes from the reference simulator with the cable lengths held (as a
position-controlled robot holds them): a 1-unit robot at q = (45°, 45°), a few free
samples, then pure moments in the unit's bending plane at its end disk. A moment in
the bending plane twists the backbone, which the linear (non-twisting) estimator
misreads by 6–9 % here; the rod model, which models the twist, recovers it.
"""

import csv
import json
import math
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
from tests.cli_run import run_in_process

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
    """Unit moment direction ⊥ z_0 in the bending plane (reproduce._common.moment_dirs)."""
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


_run = run_in_process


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
    return _estimate(log, tmp_path_factory.mktemp("linear"), "--model", "cc-mean")


@pytest.fixture(scope="module")
def refined(log: Log, tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The default flags: the rod model."""
    return _estimate(log, tmp_path_factory.mktemp("rod"))


def test_contact_rows_as_expected(log: Log, linear: Run, refined: Run) -> None:
    _, applied = log
    for rows, _ in (linear, refined):
        units = [r["contact_unit"] for r in rows]
        assert units == ["0"] * FIRST_CONTACT + ["1"] * (len(applied) - FIRST_CONTACT)
        assert all(r["valid"] == "1" for r in rows)


def test_default_rod_recovers_the_moment(log: Log, linear: Run, refined: Run) -> None:
    """Default (rod) torque within 1 % of the applied moment; cc-mean off by > 5 %."""
    _, applied = log
    for k in range(FIRST_CONTACT, len(applied)):
        assert _rel(refined[0][k], applied[k]) < ROD_REL, k
        assert _rel(linear[0][k], applied[k]) > LINEAR_MIN_REL, k


def test_rod_keeps_everything_else(log: Log, linear: Run, refined: Run) -> None:
    """Same columns and rows; free rows and every row's dM are the linear estimator's;
    the model_status column says which model's values each row holds."""
    lin_rows, ref_rows = linear[0], refined[0]
    assert len(lin_rows) == len(ref_rows)
    dm_cols = [c for c in output_columns(1) if c.startswith("dM_")]
    for k, (a, b) in enumerate(zip(lin_rows, ref_rows, strict=True)):
        assert [a[c] for c in dm_cols] == [b[c] for c in dm_cols], k
        assert a["model_status"] == "linear" and b["model_status"] == "rod", k
        if k < FIRST_CONTACT:
            assert {c: a[c] for c in a if c != "model_status"} == {
                c: b[c] for c in b if c != "model_status"
            }, k
        else:
            # contact on unit 1: the force and point are not observable, left empty
            assert b["observable"] == "0" and b["force_base_x_N"] == "", k
    assert linear[1]["model"] == "cc-mean" and refined[1]["model"] == "rod"
    assert refined[1]["fallback_rows"] == 0


def test_refine_flags_are_deprecated_no_ops(log: Log, refined: Run, tmp_path: Path) -> None:
    """--refine rod --refine-every 3: accepted, a note on stderr, the default output."""
    path, _ = log
    out = tmp_path / "o.csv"
    res = _run(
        "estimate", "--robot", ROBOT, "--in", str(path), "--out", str(out),
        "--baseline", "tare", "--tare-rows", str(N_FREE), "--refine", "rod",
        "--refine-every", "3",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "deprecated" in res.stderr
    with out.open() as fh:
        assert list(csv.DictReader(fh)) == refined[0]


def test_refine_every_bad_value_named(log: Log, tmp_path: Path) -> None:
    path, _ = log
    res = _run(
        "estimate", "--robot", ROBOT, "--in", str(path), "--out", str(tmp_path / "o.csv"),
        "--refine", "rod", "--refine-every", "0",
    )  # fmt: skip
    assert res.returncode != 0
    assert "--refine-every" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.csv").exists()
