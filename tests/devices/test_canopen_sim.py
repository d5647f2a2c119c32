"""The strict simulated CiA 402 drive itself (issue 21 point 8), driven by raw SDO, NMT,
PDO and SYNC frames from a python-canopen host on python-can's virtual bus."""

from __future__ import annotations

import struct
import time
import uuid
from collections.abc import Iterator
from typing import Any

import pytest

canopen = pytest.importorskip("canopen")

from cathsense.devices.robot import cia402 as c  # noqa: E402
from cathsense.devices.robot.cia402 import State  # noqa: E402
from cathsense.devices.robot.drive_sim import SimDrive, SimDriveBus  # noqa: E402

NODE = 5


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Host:
    """A bare python-canopen master on the channel: SDO client, NMT, raw frames."""

    def __init__(self, channel: str) -> None:
        self.net = canopen.Network()
        self.net.NOTIFIER_CYCLE = 0.05
        self.net.connect(interface="virtual", channel=channel)
        self.node = canopen.RemoteNode(NODE, canopen.ObjectDictionary())
        self.node.sdo.RESPONSE_TIMEOUT = 0.3
        self.net.add_node(self.node)
        self.frames: dict[int, list[bytes]] = {}

    def listen(self, can_id: int) -> list[bytes]:
        got: list[bytes] = []
        self.frames[can_id] = got
        self.net.subscribe(can_id, lambda _id, data, _ts: got.append(bytes(data)))
        return got

    def write(self, index: int, value: int, sub: int = 0, size: int = 4) -> None:
        self.node.sdo.download(index, sub, value.to_bytes(size, "little", signed=value < 0))

    def read(self, index: int, sub: int = 0) -> int:
        return int.from_bytes(self.node.sdo.upload(index, sub), "little")

    def abort_code(self, index: int, value: int, sub: int = 0, size: int = 4) -> int:
        with pytest.raises(canopen.SdoAbortedError) as info:
            self.write(index, value, sub, size)
        return int(info.value.code)

    def map_tpdo1(self) -> None:
        """TPDO1 = statusword, on every SYNC, in the CiA 301 order."""
        self.write(c.TPDO_COMM, 0x80000180 + NODE, 1)
        self.write(c.TPDO_COMM, 1, 2, size=1)
        self.write(c.TPDO_MAP, 0, 0, size=1)
        self.write(c.TPDO_MAP, c.STATUSWORD << 16 | 16, 1)
        self.write(c.TPDO_MAP, 1, 0, size=1)
        self.write(c.TPDO_COMM, 0x180 + NODE, 1)

    def close(self) -> None:
        self.net.disconnect()


def _bus(**kw: Any) -> SimDriveBus:
    return SimDriveBus([NODE], channel=f"sim-{uuid.uuid4().hex[:8]}", **kw)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def rig(clock: FakeClock) -> Iterator[tuple[SimDrive, Host]]:
    with _bus(clock=clock) as bus:
        host = Host(bus.channel)
        try:
            yield bus.drives[NODE], host
        finally:
            host.close()


def _wait(pred: Any, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.002)
    return False


def test_missing_objects_and_read_only_writes_abort(rig: tuple[SimDrive, Host]) -> None:
    _, host = rig
    assert host.abort_code(0x2000, 1) == 0x06020000
    assert host.abort_code(c.TPDO_COMM, 1, sub=4, size=1) == 0x06090011
    assert host.abort_code(c.STATUSWORD, 0, size=2) == 0x06010002
    assert host.abort_code(c.MODES_OF_OPERATION, 3, size=1) == 0x06090030  # velocity: no


def test_pdo_mapping_only_in_the_standard_order(rig: tuple[SimDrive, Host]) -> None:
    _, host = rig
    host.map_tpdo1()
    # the PDO exists: its mapping and COB-ID are frozen
    assert host.abort_code(c.TPDO_MAP, 0, 0, size=1) == 0x06010000
    assert host.abort_code(c.TPDO_COMM, 0x190 + NODE, 1) == 0x06090030
    host.write(c.TPDO_COMM, 0x80000180 + NODE, 1)  # 1. disable
    assert host.abort_code(c.TPDO_MAP, c.POSITION_ACTUAL << 16 | 32, 2) == 0x06010000  # count≠0
    host.write(c.TPDO_MAP, 0, 0, size=1)  # 2. clear the count
    assert host.abort_code(c.TPDO_MAP, 0x2000 << 16 | 16, 1) == 0x06020000  # no such object
    assert host.abort_code(c.TPDO_MAP, c.RATED_TORQUE_MNM << 16 | 32, 1) == 0x06040041
    assert host.abort_code(c.TPDO_MAP, c.STATUSWORD << 16 | 32, 1) == 0x06040043  # length
    assert host.abort_code(c.RPDO_MAP, c.STATUSWORD << 16 | 16, 1) == 0x06040041  # read-only
    assert host.abort_code(c.TPDO_MAP, 2, 0, size=1) == 0x06040043  # entry 2 unset
    host.write(c.TPDO_MAP, c.POSITION_ACTUAL << 16 | 32, 1)  # 3. map
    host.write(c.TPDO_MAP, 1, 0, size=1)  # 4. count
    host.write(c.TPDO_COMM, 0x180 + NODE, 1)  # 5. enable
    assert host.read(c.TPDO_MAP, 1) == c.POSITION_ACTUAL << 16 | 32


def test_unmappable_objects_are_refused(clock: FakeClock) -> None:
    with _bus(clock=clock, unmappable=[c.TORQUE_ACTUAL]) as bus:
        host = Host(bus.channel)
        try:
            host.write(c.TPDO_MAP, 0, 0, size=1)
            assert host.abort_code(c.TPDO_MAP, c.TORQUE_ACTUAL << 16 | 16, 1) == 0x06040041
        finally:
            host.close()


def test_pdos_only_in_operational(rig: tuple[SimDrive, Host]) -> None:
    drive, host = rig
    host.map_tpdo1()
    got = host.listen(0x180 + NODE)
    host.net.sync.transmit()
    time.sleep(0.05)
    assert got == [] and drive.tpdos_sent == {}
    host.node.nmt.state = "OPERATIONAL"
    assert _wait(lambda: drive.nmt_state == "OPERATIONAL")
    host.net.sync.transmit()
    assert _wait(lambda: len(got) == 1)
    assert struct.unpack("<H", got[0])[0] & 0x6F == 0x40  # switch on disabled


def test_state_changes_take_time_and_act_on_the_state_shown(
    rig: tuple[SimDrive, Host], clock: FakeClock
) -> None:
    drive, host = rig
    host.write(c.CONTROLWORD, c.CMD_SHUTDOWN, size=2)
    assert c.decode_state(host.read(c.STATUSWORD)) is State.SWITCH_ON_DISABLED
    # a host that does not wait: "switch on" acts on the state still shown and is lost
    host.write(c.CONTROLWORD, c.CMD_SWITCH_ON, size=2)
    clock.t += 0.01
    assert drive.state is State.SWITCH_ON_DISABLED
    host.write(c.CONTROLWORD, c.CMD_SHUTDOWN, size=2)
    clock.t += drive.state_delay_s * 0.9
    assert drive.state is State.SWITCH_ON_DISABLED
    clock.t += drive.state_delay_s * 0.2
    assert drive.state is State.READY_TO_SWITCH_ON


def test_fault_reset_refused_while_the_cause_remains(
    rig: tuple[SimDrive, Host], clock: FakeClock
) -> None:
    drive, host = rig
    drive.inject_fault(0x2310, persistent=True)
    for cw in (0, c.CMD_FAULT_RESET):
        host.write(c.CONTROLWORD, cw, size=2)
    clock.t += 0.1
    assert drive.state is State.FAULT and host.read(c.ERROR_CODE) == 0x2310
    drive.clear_fault_cause()
    for cw in (0, c.CMD_FAULT_RESET):
        host.write(c.CONTROLWORD, cw, size=2)
    clock.t += 0.1
    assert drive.state is State.SWITCH_ON_DISABLED and host.read(c.ERROR_CODE) == 0


def test_producer_and_consumer_heartbeat() -> None:
    with _bus() as bus:
        drive, host = bus.drives[NODE], Host(bus.channel)
        try:
            host.write(c.PRODUCER_HEARTBEAT_MS, 10, size=2)
            assert host.node.nmt.wait_for_heartbeat(0.5) == "PRE-OPERATIONAL"
            host.write(c.CONSUMER_HEARTBEAT, 100 << 16 | 150, 1)
            time.sleep(0.2)
            assert drive.host_losses == 0  # monitoring runs from the first heartbeat on
            beat = host.net.send_periodic(0x700 + 100, [0x05], 0.01)
            time.sleep(0.2)
            assert drive.host_losses == 0
            beat.stop()
            assert _wait(lambda: drive.host_losses == 1)
        finally:
            host.close()


def test_quirk_mode_accepted_but_not_switched(clock: FakeClock) -> None:
    with _bus(clock=clock, quirks=["mode_not_switched"]) as bus:
        host = Host(bus.channel)
        try:
            host.write(c.MODES_OF_OPERATION, c.MODE_CYCLIC_SYNC_POSITION, size=1)
            clock.t += 1.0
            assert host.read(c.MODES_OF_OPERATION) == 8 and host.read(c.MODES_DISPLAY) == 0
        finally:
            host.close()


def test_quirk_newest_rpdo_per_sync_misses_back_to_back_edges() -> None:
    with _bus(quirks=["newest_rpdo_per_sync"], state_delay_s=0.0) as bus:
        drive = bus.drives[NODE]
        host = Host(bus.channel)
        try:
            host.write(c.MODES_OF_OPERATION, c.MODE_PROFILE_POSITION, size=1)
            for sub, value, size in ((1, 0x80000200 + NODE, 4), (2, 255, 1)):
                host.write(c.RPDO_COMM, value, sub, size)
            host.write(c.RPDO_MAP, 0, 0, size=1)
            host.write(c.RPDO_MAP, c.CONTROLWORD << 16 | 16, 1)
            host.write(c.RPDO_MAP, c.TARGET_POSITION << 16 | 32, 2)
            host.write(c.RPDO_MAP, 2, 0, size=1)
            host.write(c.RPDO_COMM, 0x200 + NODE, 1)
            for cw in (c.CMD_SHUTDOWN, c.CMD_SWITCH_ON, c.CMD_ENABLE_OPERATION):
                host.write(c.CONTROLWORD, cw, size=2)
            host.node.nmt.state = "OPERATIONAL"
            assert _wait(lambda: drive.state is State.OPERATION_ENABLED)
            edge = c.CMD_ENABLE_OPERATION | c.CW_NEW_SET_POINT
            for n, target in enumerate((1000, 2000), start=1):
                for cw in (c.CMD_ENABLE_OPERATION, edge):  # the old latch: 2 frames a cycle
                    host.net.send_message(0x200 + NODE, struct.pack("<Hi", cw, target))
                host.net.sync.transmit()
                assert _wait(lambda n=n: drive.syncs_seen == n)
            # only the newest frame counts: bit 4 stayed high, the second edge is lost
            assert drive.setpoints == [1000]
            host.net.send_message(0x200 + NODE, struct.pack("<Hi", c.CMD_ENABLE_OPERATION, 0))
            host.net.sync.transmit()
            host.net.send_message(0x200 + NODE, struct.pack("<Hi", edge, 3000))
            host.net.sync.transmit()  # one frame per cycle: the edge is seen
            assert _wait(lambda: drive.setpoints == [1000, 3000])
        finally:
            host.close()


def test_quirk_default_tpdo2_runs_on_its_timer_in_operational() -> None:
    with _bus(quirks=["default_tpdo2"]) as bus:
        host = Host(bus.channel)
        try:
            got = host.listen(0x280 + NODE)
            time.sleep(0.05)
            assert got == []  # pre-operational
            host.node.nmt.state = "OPERATIONAL"
            assert _wait(lambda: len(got) >= 3)
            assert len(got[0]) == 6
        finally:
            host.close()


def test_bad_simulator_settings_are_named() -> None:
    with pytest.raises(ValueError, match="quirks: unknown bogus"):
        SimDrive(1, quirks=["bogus"])
    with pytest.raises(ValueError, match="per_drive"):
        SimDriveBus([1], per_drive={2: {}})
