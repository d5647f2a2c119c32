"""The canopen robot backend against simulated CiA 402 drives on python-can's virtual bus."""

from __future__ import annotations

import math
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cathsense.devices.robot import MissingExtraError, RobotBackendError, open_robot
from cathsense.devices.robot.canopen_backend import CanopenConfig, CanopenRobot
from cathsense.devices.robot.cia402 import State
from cathsense.devices.robot.drive_sim import SimDriveBus
from cathsense.robot import load_robot

NODES = ((11, 12, 13),)
CPR = 4096.0


def _channel() -> str:
    return f"cathsense-test-{uuid.uuid4().hex[:8]}"


def _wait(pred: object, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(0.002)
    return False


@pytest.fixture
def channel() -> str:
    return _channel()


@pytest.fixture
def drives(channel: str) -> Iterator[SimDriveBus]:
    with SimDriveBus([n for row in NODES for n in row], channel=channel, tau_s=0.002) as bus:
        yield bus


def _config(channel: str, **kw: object) -> CanopenConfig:
    base: dict[str, object] = {
        "node_ids": NODES,
        "interface": "virtual",
        "channel": channel,
        "counts_per_rev": CPR,
        "heartbeat_ms": 10,
        "heartbeat_timeout_s": 0.5,  # margins for a loaded machine
        "feedback_timeout_s": 1.0,
        "sdo_timeout_s": 0.5,
    }
    base.update(kw)
    return CanopenConfig(**base)  # type: ignore[arg-type]


def _settle(robot: CanopenRobot, target: np.ndarray, n: int = 40) -> None:
    for _ in range(n):
        robot.command(target)
        assert robot.wait_feedback(1.0)
        time.sleep(0.001)


@pytest.fixture
def robot(drives: SimDriveBus, channel: str) -> Iterator[CanopenRobot]:
    with CanopenRobot(load_robot("article-1unit"), _config(channel)) as r:
        r.enable()
        yield r


def test_enable_puts_every_drive_in_operation_enabled(
    robot: CanopenRobot, drives: SimDriveBus
) -> None:
    assert all(d.state is State.OPERATION_ENABLED for d in drives.drives.values())
    state = robot.read()
    assert state.fault is None and not state.held
    assert state.position_rad.shape == (1, 3)


def test_move_reaches_the_set_points(robot: CanopenRobot, drives: SimDriveBus) -> None:
    target = np.array([[0.4, -0.25, 0.1]])
    _settle(robot, target)
    counts = [drives.drives[n].target_counts for n in NODES[0]]
    np.testing.assert_array_equal(counts, np.round(target[0] * CPR / (2 * math.pi)))
    quantum = 2 * math.pi / CPR
    np.testing.assert_allclose(robot.read().position_rad, target, atol=quantum)


def test_read_torque_per_mille_of_rated(robot: CanopenRobot, drives: SimDriveBus) -> None:
    loads = [0.0123, -0.2, 0.5]  # rated torque 1 N·m → 1 mN·m per count
    for n, tau in zip(NODES[0], loads, strict=True):
        drives.drives[n].load_torque_Nm = tau
    robot.command(np.zeros((1, 3)))
    assert robot.wait_feedback(1.0)
    np.testing.assert_allclose(robot.read().torque_Nm[0], loads, atol=0.5e-3 + 1e-12)


def test_current_read_out_uses_the_torque_constant(channel: str) -> None:
    kt = 0.05
    ids = [n for row in NODES for n in row]
    with (
        SimDriveBus(
            ids, channel=channel, torque_constant_Nm_per_A=kt, rated_current_mA=2000
        ) as bus,
        CanopenRobot(
            config=_config(channel, torque_source="current", torque_constant_Nm_per_A=kt)
        ) as r,
    ):
        r.enable()
        bus.drives[12].load_torque_Nm = 0.03  # 0.6 A of 2 A rated → 300 ‰
        r.command(np.zeros((1, 3)))
        assert r.wait_feedback(1.0)
        assert r.read().torque_Nm[0, 1] == pytest.approx(0.03, abs=kt * 2e-3)


def test_fault_holds_the_robot_and_reports(robot: CanopenRobot, drives: SimDriveBus) -> None:
    _settle(robot, np.array([[0.2, 0.2, 0.2]]), n=10)
    drives.drives[13].inject_fault()
    assert _wait(lambda: robot.read().fault is not None)
    state = robot.read()
    assert "node 13" in (state.fault or "") and state.held
    assert _wait(lambda: drives.drives[11]._halt and drives.drives[12]._halt)
    before = [drives.drives[n].target_counts for n in (11, 12)]
    _settle(robot, np.array([[1.0, 1.0, 1.0]]), n=5)  # dropped while held
    assert [drives.drives[n].target_counts for n in (11, 12)] == before
    # enable() resets the fault and follows set-points again
    robot.enable()
    assert robot.read().fault is None
    assert all(d.state is State.OPERATION_ENABLED for d in drives.drives.values())
    _settle(robot, np.array([[1.0, 1.0, 1.0]]), n=5)
    assert drives.drives[11].target_counts == round(CPR / (2 * math.pi))


def test_heartbeat_loss_holds_the_robot(robot: CanopenRobot, drives: SimDriveBus) -> None:
    drives.drives[12].go_silent()
    assert _wait(lambda: robot.read().fault is not None)
    state = robot.read()
    assert "node 12" in (state.fault or "") and "heartbeat" in (state.fault or "")
    assert _wait(lambda: drives.drives[11]._halt and drives.drives[13]._halt)


def test_feedback_loss_without_heartbeat_holds_the_robot(drives: SimDriveBus, channel: str) -> None:
    with CanopenRobot(config=_config(channel, heartbeat_ms=0, feedback_timeout_s=0.05)) as r:
        r.enable()
        drives.drives[11].go_silent()
        assert _wait(lambda: (r.command(np.zeros((1, 3))), r.read().fault)[1] is not None)
        assert "node 11" in (r.read().fault or "") and "TPDO" in (r.read().fault or "")


def test_hold_with_quick_stop(drives: SimDriveBus, channel: str) -> None:
    with CanopenRobot(config=_config(channel, hold_action="quick_stop")) as r:
        r.enable()
        r.hold("e-stop")
        assert _wait(
            lambda: all(d.state is State.QUICK_STOP_ACTIVE for d in drives.drives.values())
        )
        assert r.read().fault == "e-stop"
        r.enable()
        assert all(d.state is State.OPERATION_ENABLED for d in drives.drives.values())


def test_cyclic_synchronous_mode_and_polarity(drives: SimDriveBus, channel: str) -> None:
    cfg = _config(channel, mode="csp", sync_period_s=0.005, polarity=((1, -1, 1),))
    with open_robot("canopen", config=cfg) as r:
        r.enable()
        target = np.array([[0.3, 0.3, -0.3]])
        _settle(r, target)
        assert drives.drives[12].target_counts == -round(0.3 * CPR / (2 * math.pi))
        np.testing.assert_allclose(r.read().position_rad, target, atol=2 * math.pi / CPR)


def test_missing_node_is_named(drives: SimDriveBus, channel: str) -> None:
    cfg = _config(channel, node_ids=((11, 12, 14),), sdo_timeout_s=0.3)
    with pytest.raises(RobotBackendError, match="node 14"):
        CanopenRobot(config=cfg).open()


def test_non_finite_command_never_reaches_a_drive(robot: CanopenRobot, drives: SimDriveBus) -> None:
    with pytest.raises(ValueError, match="unit 1, cable 2"):
        robot.command(np.array([[0.0, math.nan, 0.0]]))
    with pytest.raises(ValueError, match=r"shape \(1, 3\)"):
        robot.command(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="position range"):
        robot.command(np.array([[1e9, 0.0, 0.0]]))
    assert all(d.target_counts == 0 for d in drives.drives.values())


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"node_ids": [[1, 2, 3], [3, 4, 5]]}, "duplicate"),
        ({"node_ids": [[1, 2]]}, "node_ids"),
        ({"node_ids": [[1, 2, 200]]}, "1…127"),
        ({"node_ids": [[1, 2, 3]], "mode": "velocity"}, "mode"),
        ({"node_ids": [[1, 2, 3]], "counts_per_rev": 0}, "counts_per_rev"),
        ({"node_ids": [[1, 2, 3]], "polarity": [[1, 0, 1]]}, "polarity"),
        ({"node_ids": [[1, 2, 3]], "bogus": 1}, "bogus"),
        ({"mode": "pp"}, "node_ids is required"),
    ],
)
def test_bad_config_names_the_key(table: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CanopenConfig.from_mapping(table)


def test_config_from_toml_and_unit_count(tmp_path: Path) -> None:
    p = tmp_path / "rig.toml"
    p.write_text('[canopen]\ninterface = "virtual"\nnode_ids = [[1, 2, 3], [4, 5, 6]]\n')
    cfg = CanopenConfig.from_toml(p)
    assert cfg.n_units == 2 and cfg.node_ids[1] == (4, 5, 6)
    (tmp_path / "bad.toml").write_text("[canopen]\nnode_ids = [[1, 2, 3]]\nfoo = 2\n")
    with pytest.raises(ValueError, match=r"bad\.toml.*foo"):
        CanopenConfig.from_toml(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="node_ids: 2 units configured"):
        CanopenRobot(load_robot("article-3unit"), cfg)


def test_missing_canopen_names_the_extra(monkeypatch: pytest.MonkeyPatch, channel: str) -> None:
    monkeypatch.setitem(sys.modules, "canopen", None)
    with pytest.raises(MissingExtraError, match=r"cathsense\[canopen\]"):
        CanopenRobot(config=_config(channel))
