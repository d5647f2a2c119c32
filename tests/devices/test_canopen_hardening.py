"""The canopen backend against the strict simulated drive (issue 21, points 1–7): errors
that name the drive and object, verified modes, csp on a steady SYNC, the pp set-point
handshake, no stray PDOs, host-loss protection, EMCY warnings vs faults."""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("canopen")

from cathsense.devices.robot import RobotBackendError
from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot.canopen_backend import CanopenConfig, CanopenRobot
from cathsense.devices.robot.cia402 import State
from cathsense.devices.robot.drive_sim import SimDriveBus
from cathsense.devices.robot.sdo_errors import ABORT_CODES, describe_abort

NODES = ((11, 12, 13),)
IDS = [n for row in NODES for n in row]
CPR = 4096.0
K = CPR / (2 * math.pi)  # counts per rad


def _wait(pred: Any, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.002)
    return False


def _config(channel: str, **kw: object) -> CanopenConfig:
    base: dict[str, object] = {
        "node_ids": NODES,
        "interface": "virtual",
        "channel": channel,
        "counts_per_rev": CPR,
        "heartbeat_ms": 10,
        "heartbeat_timeout_s": 0.5,  # margins for a loaded machine
        "feedback_timeout_s": 1.0,
        "host_heartbeat_ms": 10,
        "host_heartbeat_timeout_ms": 200,
        "sdo_timeout_s": 0.5,
        "state_timeout_s": 0.5,
    }
    base.update(kw)
    return CanopenConfig(**base)  # type: ignore[arg-type]


@pytest.fixture
def channel() -> str:
    return f"cathsense-hard-{uuid.uuid4().hex[:8]}"


def _bus(channel: str, **kw: Any) -> SimDriveBus:
    return SimDriveBus(IDS, channel=channel, tau_s=0.002, **kw)


@pytest.fixture
def drives(channel: str) -> Iterator[SimDriveBus]:
    with _bus(channel) as bus:
        yield bus


# -- 1. errors name unit, cable, node, object and the abort code's meaning ---------------
@pytest.mark.parametrize(
    ("drive_kw", "cfg_kw", "match"),
    [
        (
            {"omit_objects": [c.RATED_TORQUE_MNM]},
            {},
            r"open: rated torque: unit 1 cable 2 \(node 12\): SDO read of 0x6076:00 "
            r"\(rated torque\) aborted with 0x06020000: object does not exist",
        ),
        (
            {"supported_modes": [c.MODE_PROFILE_POSITION]},
            {"mode": "csp", "sync_period_s": 0.005},
            r"unit 1 cable 2 \(node 12\): SDO write 8 of 0x6060:00 \(modes of operation\) "
            r"aborted with 0x06090030: invalid value",
        ),
        (
            {"unmappable": [c.TORQUE_ACTUAL]},
            {},
            r"unit 1 cable 2 \(node 12\): SDO write .* of 0x1A00:03 \(TPDO1 mapping entry 3\) "
            r"aborted with 0x06040041: object cannot be mapped",
        ),
    ],
)
def test_open_failures_name_the_drive_object_and_abort_code(
    channel: str, drive_kw: dict[str, Any], cfg_kw: dict[str, Any], match: str
) -> None:
    with _bus(channel, per_drive={12: drive_kw}):
        robot = CanopenRobot(config=_config(channel, **cfg_kw))
        with pytest.raises(RobotBackendError, match=match) as info:
            robot.open()
        assert info.value.__cause__ is None and not robot.is_open


def test_enable_failure_under_local_control_is_named(channel: str) -> None:
    with (
        _bus(channel, per_drive={13: {"local_control": True}}),
        CanopenRobot(config=_config(channel)) as robot,
        pytest.raises(
            RobotBackendError,
            match=r"enable: shutdown: unit 1 cable 3 \(node 13\): SDO write 6 of 0x6040:00 "
            r"\(controlword\) aborted with 0x08000021: .*local control",
        ),
    ):
        robot.enable()


def test_node_lost_during_enable_is_named(drives: SimDriveBus, channel: str) -> None:
    with CanopenRobot(config=_config(channel, sdo_timeout_s=0.3)) as robot:
        drives.drives[12].go_silent()
        with pytest.raises(
            RobotBackendError,
            match=r"enable: unit 1 cable 2 \(node 12\): SDO read of 0x6041:00 \(statusword\) "
            r"failed: no valid SDO answer .*node is lost",
        ):
            robot.enable()


def test_refused_fault_reset_names_the_error_code(drives: SimDriveBus, channel: str) -> None:
    with CanopenRobot(config=_config(channel)) as robot:
        robot.enable()
        drives.drives[11].inject_fault(0x2310, persistent=True)
        assert _wait(lambda: robot.read().fault is not None)
        with pytest.raises(
            RobotBackendError,
            match=r"node 11\) did not reach 'switch on disabled' after fault reset.*refuses "
            r"the fault reset while the cause remains \(error code 0x603F = 0x2310",
        ):
            robot.enable()
        drives.drives[11].clear_fault_cause()
        robot.enable()
        assert robot.read().fault is None


def test_abort_code_table() -> None:
    assert len(ABORT_CODES) >= 30 and all(k >> 24 in (5, 6, 8) for k in ABORT_CODES)
    assert "local control" in describe_abort(0x08000021)
    assert "vendor-specific" in describe_abort(0x0800ABCD)


# -- 2. verify what was asked --------------------------------------------------------------
def test_mode_accepted_but_not_switched_is_refused(channel: str) -> None:
    with (
        _bus(channel, per_drive={13: {"quirks": ["mode_not_switched"]}}),
        pytest.raises(
            RobotBackendError,
            match=r"unit 1 cable 3 \(node 13\): modes of operation display 0x6061 reads 0 .* "
            r"0x6060 = 1 \(profile position\): the drive accepted the mode but did not switch",
        ),
    ):
        CanopenRobot(config=_config(channel)).open()


def test_rated_torque_of_zero_is_refused(channel: str) -> None:
    with _bus(channel, per_drive={12: {"rated_torque_mNm": 0}}):
        with pytest.raises(RobotBackendError, match=r"node 12\): rated torque 0x6076 reads 0"):
            CanopenRobot(config=_config(channel)).open()
        # a configured rated torque needs no 0x6076
        with CanopenRobot(config=_config(channel, rated_torque_Nm=1.0)) as robot:
            robot.enable()


# -- 3. csp: steady SYNC, 0x60C2 / 0x1006, a limited step per cycle ----------------------
def test_csp_syncs_on_a_steady_period_and_writes_the_interpolation_period(
    drives: SimDriveBus, channel: str
) -> None:
    period = 0.005
    with CanopenRobot(config=_config(channel, mode="csp", sync_period_s=period)) as robot:
        robot.enable()
        drive = drives.drives[11]
        assert drive.sdo_writes[c.INTERPOLATION_PERIOD, 1] == 50
        assert drive.sdo_writes[c.INTERPOLATION_PERIOD, 2] == -4  # 50·10⁻⁴ s
        assert drive.sdo_writes[c.COMM_CYCLE_PERIOD_US, 0] == 5000
        before = drive.syncs_seen
        time.sleep(0.2)  # no command(): SYNC keeps its own pace
        assert drive.syncs_seen - before >= 0.5 * 0.2 / period
        gaps = np.diff(list(drive.sync_times)[-20:])
        assert np.median(gaps) == pytest.approx(period, rel=0.3)
        assert robot.read().fault is None


def test_csp_limits_the_target_step_per_cycle(drives: SimDriveBus, channel: str) -> None:
    period, speed = 0.005, 30.0
    cfg = _config(channel, mode="csp", sync_period_s=period, csp_max_speed_rad_s=speed)
    step = cfg.csp_max_step_counts
    assert step == math.floor(speed * period * K)
    with CanopenRobot(config=cfg) as robot:
        robot.enable()
        target = np.array([[1.0, -0.5, 0.0]])  # 652 counts: many cycles away
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            robot.command(target)
            if abs(drives.drives[11].target_counts - round(K)) < 1:
                break
            time.sleep(period / 2)
        assert drives.drives[11].target_counts == round(K)
        assert drives.drives[12].target_counts == round(-0.5 * K)
        for n in IDS:
            # cycles the limit covers: SYNC gaps within the supervised two periods
            steps = [s for gap, s in drives.drives[n].csp_steps if gap <= 2 * period]
            assert len(steps) > 5 and max(steps) <= step
        assert robot.read().fault is None


def test_csp_with_another_sync_producer(drives: SimDriveBus, channel: str) -> None:
    import canopen

    other = canopen.Network()
    other.connect(interface="virtual", channel=channel)
    try:
        other.sync.start(0.005)
        cfg = _config(channel, mode="csp", sync_period_s=0.005, sync_producer=False)
        with CanopenRobot(config=cfg) as robot:
            robot.enable()
            assert (c.COMM_CYCLE_PERIOD_US, 0) not in drives.drives[11].sdo_writes
            assert robot.wait_feedback(1.0) and robot.read().fault is None
    finally:
        other.sync.stop()
        other.disconnect()


def test_csp_config_needs_a_representable_period() -> None:
    with pytest.raises(ValueError, match="sync_period_s: csp needs a steady SYNC period"):
        CanopenConfig(node_ids=NODES, mode="csp")
    with pytest.raises(ValueError, match="0x60C2"):
        CanopenConfig(node_ids=NODES, mode="csp", sync_period_s=1 / 3000)


# -- 4. pp: the set-point handshake --------------------------------------------------------
def test_pp_handshake_latches_every_set_point_on_a_newest_frame_drive(channel: str) -> None:
    with (
        _bus(channel, quirks=["newest_rpdo_per_sync"]) as bus,
        CanopenRobot(config=_config(channel)) as robot,
    ):
        robot.enable()
        wanted = []
        for k in range(50):
            theta = 0.01 * (k + 1) * ((-1) ** k)
            wanted.append(round(theta * K))
            for _ in range(6):  # a set-point takes two feedback round trips
                robot.command(np.full((1, 3), theta))
                assert robot.wait_feedback(1.0)
                if all(d.setpoints[-1:] == [wanted[-1]] for d in bus.drives.values()):
                    break
        for d in bus.drives.values():
            assert d.setpoints == wanted  # every one latched, once, in order


# -- 5. no PDOs we did not ask for -------------------------------------------------------
def test_default_pdos_of_the_drive_are_disabled(channel: str) -> None:
    with (
        _bus(channel, quirks=["default_tpdo2"]) as bus,
        CanopenRobot(config=_config(channel)) as robot,
    ):
        robot.enable()
        time.sleep(0.05)
        for d in bus.drives.values():
            assert d.tpdos_sent.get(2, 0) == 0
            assert d.sdo_writes[c.TPDO_COMM + 1, 1] & c.PDO_INVALID
        robot.command(np.zeros((1, 3)))
        assert robot.wait_feedback(1.0)
        assert all(d.tpdos_sent.get(1, 0) >= 1 for d in bus.drives.values())


# -- 6. host loss: 0x1016 + 0x6007; close() ends where a lost host would -----------------
_SAFE = {"disable_voltage": State.SWITCH_ON_DISABLED, "quick_stop": State.QUICK_STOP_ACTIVE}


@pytest.mark.parametrize("action", sorted(_SAFE))
def test_host_loss_and_close_reach_the_same_safe_state(channel: str, action: str) -> None:
    cfg = _config(channel, host_loss_action=action)
    code = {"disable_voltage": c.ABORT_DISABLE_VOLTAGE, "quick_stop": c.ABORT_QUICK_STOP}
    with _bus(channel) as bus:
        # the host dies: its heartbeat and SYNC stop, nothing else is sent
        robot = CanopenRobot(config=cfg)
        robot.open()
        robot.enable()
        for d in bus.drives.values():
            assert d.sdo_writes[c.CONSUMER_HEARTBEAT, 1] == 127 << 16 | 200
            assert d.sdo_writes[c.ABORT_CONNECTION_OPTION, 0] == code[action]
        robot._host_heartbeat.stop()
        assert _wait(lambda: all(d.host_losses == 1 for d in bus.drives.values()))
        assert _wait(lambda: all(d.state is _SAFE[action] for d in bus.drives.values()))
        lost = {(d.state, d.nmt_state) for d in bus.drives.values()}
        robot._network.disconnect()
        robot._network = None
    with _bus(channel) as bus:
        # an orderly close
        with CanopenRobot(config=cfg) as robot:
            robot.enable()
        assert _wait(lambda: all(d.state is _SAFE[action] for d in bus.drives.values()))
        assert {(d.state, d.nmt_state) for d in bus.drives.values()} == lost
        assert lost == {(_SAFE[action], "PRE-OPERATIONAL")}
        time.sleep(0.45)  # > 2 consumer times: the cleared 0x1016 raises no alarm
        assert all(d.host_losses == 0 for d in bus.drives.values())


# -- 7. EMCY: warnings vs faults -----------------------------------------------------------
def test_emcy_warnings_do_not_hold_faults_do(drives: SimDriveBus, channel: str) -> None:
    cfg = _config(channel, emcy_warning_codes=(0xFF01,), emcy_fault_codes=(0xFF02,))
    with CanopenRobot(config=cfg) as robot:
        robot.enable()
        drives.drives[11].send_emcy(0x4210, 0x08)  # temperature, no generic error: warning
        drives.drives[12].send_emcy(0xFF01, 0x81)  # vendor code configured as a warning
        assert _wait(lambda: len(robot.warnings) == 2)
        assert "node 11" in robot.warnings[0] and "0x4210" in robot.warnings[0]
        assert robot.read().fault is None and not robot.read().held
        drives.drives[13].send_emcy(0xFF02, 0x00)  # vendor code configured as a fault
        assert _wait(lambda: robot.read().fault is not None)
        assert "node 13" in (robot.read().fault or "") and robot.read().held


def test_emcy_classification() -> None:
    robot = CanopenRobot(
        config=CanopenConfig(node_ids=NODES, emcy_warning_codes=(0xFF10,), emcy_fault_codes=(1,))
    )
    assert robot.classify_emcy(0x8611, 0x21) == "fault"  # generic error bit set
    assert robot.classify_emcy(0x4210, 0x08) == "warning"
    assert robot.classify_emcy(0x0000, 0x00) == "reset"
    assert robot.classify_emcy(0xFF10, 0x01) == "warning"  # configured
    assert robot.classify_emcy(0x0001, 0x00) == "fault"  # configured
    with pytest.raises(ValueError, match="emcy_warning_codes"):
        CanopenConfig(node_ids=NODES, emcy_warning_codes=(5,), emcy_fault_codes=(5,))
    table = {"node_ids": [[1, 2, 3]], "emcy_warning_codes": [0xFF01]}
    assert CanopenConfig.from_mapping(table).emcy_warning_codes == (0xFF01,)
