"""MCAP recording: every channel round-trips, crash-truncated files, `log export`."""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cathsense.cli.main import main
from cathsense.devices.master import MasterInput
from cathsense.devices.robot import MotorState
from cathsense.io.mcap_schema import BLOCKS, FOXGLOVE
from cathsense.io.recording import CHANNELS, LogReader, Recorder, RecordingError
from cathsense.kinematics import joints_from_motor_angles
from cathsense.robot import load_robot, robot_to_dict

ROBOT = load_robot("article-3unit")
RNG = np.random.default_rng(3)


def _fill(rec: Recorder, n: int = 20) -> list[dict[str, np.ndarray]]:
    truth = []
    for k in range(n):
        t = 1.0 + k * 1e-3
        pos, tau, T = RNG.normal(size=(3, 3)), RNG.normal(size=(3, 3)), RNG.uniform(0, 9, (3, 3))
        rec.master_input(MasterInput(t, "joint", 2, (0.1 * k, 0.2), None, True, k == n - 1))
        rec.setpoint(t, pos + 0.01, np.full((3, 2), 0.3))
        rec.motor_state(MotorState(t, pos, tau, None if k else "boot", False))
        rec.tensions(t, T)
        rec.estimate(t, {"contact_unit": 2, "torque_base_Nm": [0.01, 0.0, math.nan]})
        rec.glove_command(t, {"frequency_Hz": [0.0] * 5 + [120.0], "amplitude": [0.0] * 6})
        rec.master_feedback(t, np.zeros(3), np.array([0.0, 0.01, 0.0]))
        rec.loop_timing(t, tick=k, period_s=1e-3, late=False, compute_s=2e-4)
        truth.append({"t": np.array(t), "pos": pos, "tau": tau, "T": T})
    return truth


def test_every_channel_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(
        path, robot=ROBOT, scene={"name": "disengage"}, settings={"rate_Hz": 1000}
    ) as rec:
        truth = _fill(rec)
    log = LogReader(path)
    assert log.truncated is None
    assert set(log.channels) == {*CHANNELS, *BLOCKS, *FOXGLOVE}
    recorded = set(CHANNELS) - {"/plot/contact_torque", "/plot/glove"} | set(BLOCKS)
    assert all(log.channels[t].message_count == 20 for t in recorded)
    assert all(log.channels[t].message_encoding == "json" for t in CHANNELS)
    assert all(log.channels[t].message_encoding == "protobuf" for t in {*BLOCKS, *FOXGLOVE})
    assert log.channels["/plot/glove"].message_count == 20  # one per glove command
    msgs = list(log.messages())
    assert len(msgs) == 20 * len(recorded) + sum(
        log.channels[t].message_count for t in ("/plot/contact_torque", "/plot/glove")
    )
    states = [m for topic, _, m in msgs if topic == "/robot/motor_state"]
    for k, (m, tr) in enumerate(zip(states, truth, strict=True)):
        assert m["t_s"] == pytest.approx(float(tr["t"]))
        np.testing.assert_array_equal(m["position_rad"], tr["pos"])
        np.testing.assert_array_equal(m["torque_Nm"], tr["tau"])
        assert m["fault"] == (None if k else "boot")
    tens = [m for topic, _, m in msgs if topic == "/robot/tensions"]
    np.testing.assert_array_equal(tens[5]["tensions_N"], truth[5]["T"])
    first_input = next(m for topic, _, m in msgs if topic == "/master/input")
    assert first_input["selected_unit"] == 3 and first_input["mode"] == "joint"
    est = next(m for topic, _, m in msgs if topic == "/estimate")
    assert est["torque_base_Nm"] == [0.01, 0.0, None]  # NaN is stored as null
    assert log.settings() == {"rate_Hz": 1000}
    assert "numpy" in log.metadata["cathsense"]
    robot = log.robot()
    assert robot is not None and robot.n_units == 3
    for a, b in zip(robot_to_dict(robot)["units"], robot_to_dict(ROBOT)["units"], strict=True):
        assert a == pytest.approx(b, rel=1e-12)
    assert b'"disengage"' in log.attachments["scene.json"]


def test_crash_leaves_everything_up_to_the_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    rec = Recorder(path, robot=ROBOT, threaded=False, flush_period_s=3600)
    _fill(rec, 10)
    rec.flush()
    flushed = path.stat().st_size
    _fill(rec, 5)  # still in the open chunk: lost in a crash
    shutil.copy(path, tmp_path / "copy.mcap")  # the file as a killed process leaves it
    rec.close()
    log = LogReader(tmp_path / "copy.mcap")
    assert log.truncated is not None and "ends early" in log.truncated
    assert log.channels["/robot/motor_state"].message_count == 10
    assert log.robot() is not None
    # cut inside the last chunk: earlier chunks are still read, the cut is reported
    rec2 = Recorder(tmp_path / "cut.mcap", threaded=False, flush_period_s=3600, compression="none")
    _fill(rec2, 4)
    rec2.flush()
    size_a = (tmp_path / "cut.mcap").stat().st_size
    _fill(rec2, 4)
    rec2.flush()
    rec2.close()
    data = (tmp_path / "cut.mcap").read_bytes()
    (tmp_path / "cut2.mcap").write_bytes(data[: size_a + 40])
    cut = LogReader(tmp_path / "cut2.mcap")
    assert cut.truncated is not None
    assert cut.channels["/robot/motor_state"].message_count == 4
    assert sum(1 for _ in cut.messages(["/robot/tensions"])) == 4
    assert flushed > 0


def test_periodic_flush_in_the_background(tmp_path: Path) -> None:
    path = tmp_path / "bg.mcap"
    rec = Recorder(path, flush_period_s=0.05)
    _fill(rec, 5)
    rec.flush()
    shutil.copy(path, tmp_path / "snap.mcap")
    assert LogReader(tmp_path / "snap.mcap").channels["/loop/timing"].message_count == 5
    rec.close()
    with pytest.raises(RecordingError, match="closed"):
        rec.tensions(0.0, np.zeros((3, 3)))


def test_bad_files_and_values(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match=r"junk\.mcap"):
        LogReader(junk)
    with pytest.raises(RecordingError, match="no such file"):
        LogReader(tmp_path / "none.mcap")
    with (
        Recorder(tmp_path / "v.mcap", threaded=False) as rec,
        pytest.raises(ValueError, match="t_s"),
    ):
        rec.tensions(math.inf, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="compression"):
        Recorder(tmp_path / "w.mcap", compression="brotli")


def _export(tmp_path: Path, log: Path, *flags: str) -> list[dict[str, str]]:
    out = tmp_path / "csv"
    assert main(["log", "export", str(log), "--csv", str(out), *flags]) is None
    with open(out / "estimator_input.csv") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        assert reader.fieldnames is not None
        rows.insert(0, {k: k for k in reader.fieldnames})
    return rows


def test_export_writes_exactly_the_estimator_columns(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path, robot=ROBOT) as rec:
        truth = _fill(rec, 6)
    units, cables = range(1, 4), (1, 2, 3)
    angle_cols = [f"motor_angle_u{i}_c{j}_rad" for i in units for j in cables]
    torque_cols = [f"motor_torque_u{i}_c{j}_Nm" for i in units for j in cables]
    joint_cols = [c for i in units for c in (f"alpha_u{i}_rad", f"beta_u{i}_rad")]
    tension_cols = [f"tension_u{i}_c{j}_N" for i in units for j in cables]

    rows = _export(tmp_path, path)
    assert list(rows[0]) == ["t_s", *angle_cols, *torque_cols]
    assert len(rows) - 1 == 6
    np.testing.assert_array_equal([float(rows[3][c]) for c in angle_cols], truth[2]["pos"].ravel())
    np.testing.assert_array_equal([float(rows[3][c]) for c in torque_cols], truth[2]["tau"].ravel())

    rows = _export(tmp_path, path, "--joints", "--tensions")
    assert list(rows[0]) == ["t_s", *joint_cols, *tension_cols]
    q = joints_from_motor_angles(ROBOT, truth[4]["pos"])
    np.testing.assert_allclose([float(rows[5][c]) for c in joint_cols], q.ravel(), rtol=1e-15)
    np.testing.assert_array_equal([float(rows[5][c]) for c in tension_cols], truth[4]["T"].ravel())
    assert (tmp_path / "csv" / "robot_motor_state.csv").is_file()


def test_export_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.mcap"
    Recorder(empty).close()
    with pytest.raises(SystemExit) as exc:
        main(["log", "export", str(empty), "--csv", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "no /robot/motor_state messages" in err and err.count("\n") == 1
    norobot = tmp_path / "norobot.mcap"
    with Recorder(norobot) as rec:
        _fill(rec, 2)
    with pytest.raises(SystemExit):
        main(["log", "export", str(norobot), "--csv", str(tmp_path / "o"), "--joints"])
    assert "robot.json" in capsys.readouterr().err


def test_log_info_lists_channels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    path = tmp_path / "i.mcap"
    with Recorder(path, robot=ROBOT) as rec:
        _fill(rec, 3)
    main(["log", "info", str(path)])
    info = json.loads(capsys.readouterr().out)
    assert info["channels"]["/robot/tensions"]["messages"] == 3
    assert info["truncated"] is None and "robot.json" in info["attachments"]
