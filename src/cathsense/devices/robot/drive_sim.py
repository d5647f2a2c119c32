"""A simulated CiA 402 position drive (the device side), for python-can's ``virtual`` bus.

Each :class:`SimDrive` is a ``canopen.LocalNode`` with the object dictionary of
:func:`cathsense.devices.robot.cia402.build_object_dictionary`:

- NMT slave with boot-up and producer heartbeat (0x1017, set by the host over SDO);
- the CiA 402 power state machine on controlword 0x6040 / statusword 0x6041, with fault
  reset, quick stop and halt (bit 8);
- profile-position mode (0x6060 = 1: a rising edge of the new-set-point bit latches target
  0x607A, acknowledged in statusword bit 12) and cyclic-synchronous position mode
  (0x6060 = 8: 0x607A is followed directly);
- a first-order position response p(t) → target with time constant ``tau_s``, evaluated in
  closed form (no thread, exact for any polling rate);
- a settable load torque, reported as torque actual 0x6077 (per mille of rated torque
  0x6076) and current actual 0x6078 (per mille of rated current 0x6075, through the
  torque constant);
- TPDO1 sent after every SYNC with whatever mapping the host configured; RPDO1 applied
  on receipt (objects first, then the controlword, so a set-point and its new-set-point
  edge may share one frame);
- fault injection: :meth:`SimDrive.inject_fault` (fault state + EMCY) and
  :meth:`SimDrive.go_silent` (stops heartbeat and PDOs, like a cut cable).

    with SimDriveBus([1, 2, 3], channel="test") as bus:   # the drives
        ...                                                 # host connects to "test"
        bus.drives[2].load_torque_Nm = 0.02
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from types import TracebackType
from typing import Any

from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot.cia402 import State

_POWERED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
_SYNC_COB_ID = 0x80


class SimDrive:
    """Device side of one CiA 402 drive (see the module docstring).

    node_id: CANopen node ID 1…127.
    tau_s: time constant of the first-order position response.
    start_counts: initial position actual value.
    rated_torque_mNm, rated_current_mA: the drive's 0x6076 / 0x6075.
    torque_constant_Nm_per_A: for current actual 0x6078 = τ / K_t.
    clock: monotonic time source in s (tests may pass a fake one).
    """

    def __init__(
        self,
        node_id: int,
        *,
        tau_s: float = 0.005,
        start_counts: int = 0,
        rated_torque_mNm: int = 1000,
        rated_current_mA: int = 2000,
        torque_constant_Nm_per_A: float = 0.05,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node_id: must be 1…127, got {node_id}")
        if not tau_s > 0:
            raise ValueError(f"tau_s: must be > 0, got {tau_s}")
        self.node_id = node_id
        self.tau_s = float(tau_s)
        self.torque_constant_Nm_per_A = float(torque_constant_Nm_per_A)
        self._rated_torque_mNm = float(rated_torque_mNm)
        self._rated_current_mA = float(rated_current_mA)
        self._clock = clock
        self._lock = threading.RLock()
        self._od = c.build_object_dictionary(
            node_id, rated_torque_mNm=rated_torque_mNm, rated_current_mA=rated_current_mA
        )
        self.node: Any = None
        self._state = State.SWITCH_ON_DISABLED
        self._controlword = 0
        self._mode = 0
        self._pos = float(start_counts)
        self._target = float(start_counts)
        self._demand_counts = int(start_counts)  # 0x607A as last written
        self._t = clock()
        self._ack = False
        self._halt = False
        self._error_code = 0
        self._load_torque_Nm = 0.0
        self._silent = False
        self.syncs_seen = 0
        self.position_window_counts = 10.0

    # -- simulation controls ---------------------------------------------------------
    @property
    def load_torque_Nm(self) -> float:
        return self._load_torque_Nm

    @load_torque_Nm.setter
    def load_torque_Nm(self, value: float) -> None:
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"load_torque_Nm: must be finite, got {value!r}")
        self._load_torque_Nm = v

    @property
    def state(self) -> State:
        return self._state

    @property
    def position_counts(self) -> float:
        with self._lock:
            self._advance()
            return self._pos

    @property
    def target_counts(self) -> float:
        return self._target

    def inject_fault(self, code: int = 0x8611, register: int = 0x20) -> None:
        """Enter FAULT (power stage off) and send an EMCY with ``code`` (default 0x8611,
        following error)."""
        with self._lock:
            self._advance()
            self._state = State.FAULT
            self._error_code = code
            self._ack = False
        if self.node is not None:
            self.node.emcy.send(code, register)

    def go_silent(self) -> None:
        """Stop the heartbeat and all PDO traffic (the node vanishes from the bus)."""
        self._silent = True
        if self.node is not None:
            self.node.nmt.stop_heartbeat()

    # -- network ---------------------------------------------------------------------
    def attach(self, network: Any) -> None:
        """Create the LocalNode on ``network`` (a connected canopen.Network) and boot it."""
        self.node = network.create_node(self.node_id, self._od)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_sdo_write)
        network.subscribe(0, self._on_nmt)
        network.subscribe(_SYNC_COB_ID, self._on_sync)
        self.node.nmt.send_command(0x81)  # reset: sends the boot-up message
        self.node.nmt.send_command(0x80)  # pre-operational: starts the heartbeat if set

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) >= 2 and data[1] in (0, self.node_id) and data[0] == 0x01:
            # Entering OPERATIONAL: take the PDO configuration the host wrote over SDO.
            self.node.rpdo.read()
            self.node.tpdo.read()
            for pdo_map in self.node.rpdo.map.values():
                if self._on_rpdo not in pdo_map.callbacks:
                    pdo_map.add_callback(self._on_rpdo)

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        self.syncs_seen += 1
        if self._silent or self.node.nmt.state != "OPERATIONAL":
            return
        for pdo_map in self.node.tpdo.map.values():
            if not pdo_map.enabled or pdo_map.trans_type is None or pdo_map.trans_type > 240:
                continue
            for var in pdo_map.map:
                if var.length:
                    var.raw = self._live_value(var.index)
            pdo_map.transmit()

    def _on_rpdo(self, pdo_map: Any) -> None:
        if self._silent or self.node.nmt.state != "OPERATIONAL":
            return
        values = [(var.index, var.raw) for var in pdo_map.map if var.length]
        # Objects first, the controlword last: its edges act on the new values.
        for index, value in sorted(values, key=lambda iv: iv[0] == c.CONTROLWORD):
            self._write(index, int(value))

    # -- object dictionary -----------------------------------------------------------
    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index in (
            c.STATUSWORD,
            c.POSITION_ACTUAL,
            c.TORQUE_ACTUAL,
            c.CURRENT_ACTUAL,
            c.MODES_DISPLAY,
            c.ERROR_CODE,
            c.CONTROLWORD,
            c.MODES_OF_OPERATION,
            c.TARGET_POSITION,
        ):
            return self._live_value(index)
        return None

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index in (c.CONTROLWORD, c.MODES_OF_OPERATION, c.TARGET_POSITION):
            self._write(index, int(od.decode_raw(data)))

    def _write(self, index: int, value: int) -> None:
        with self._lock:
            self._advance()
            if index == c.MODES_OF_OPERATION:
                self._mode = value
            elif index == c.TARGET_POSITION:
                self._demand_counts = value
                if (
                    self._mode == c.MODE_CYCLIC_SYNC_POSITION
                    and self._state is State.OPERATION_ENABLED
                    and not self._halt
                ):
                    self._target = float(value)
            elif index == c.CONTROLWORD:
                self._apply_controlword(value)

    def _apply_controlword(self, cw: int) -> None:
        prev = self._controlword
        self._controlword = cw
        rising = cw & ~prev
        if self._state is State.FAULT:
            if rising & c.CW_FAULT_RESET:
                self._state = State.SWITCH_ON_DISABLED
                self._error_code = 0
                if self.node is not None:
                    self.node.emcy.reset()
            return
        old = self._state
        self._state = c.next_state(old, cw)
        if self._state is State.OPERATION_ENABLED and old is not State.OPERATION_ENABLED:
            self._target = self._pos  # enabling holds where the motor is
        if self._state is State.QUICK_STOP_ACTIVE:
            self._target = self._pos  # quick stop option 6: stop and stay holding
        self._halt = bool(cw & c.CW_HALT)
        if self._state is not State.OPERATION_ENABLED:
            self._ack = False
            return
        if self._halt:
            self._target = self._pos
            return
        if self._mode == c.MODE_PROFILE_POSITION:
            if rising & c.CW_NEW_SET_POINT:
                demand = float(self._demand_counts)
                self._target = self._target + demand if cw & c.CW_RELATIVE else demand
                self._ack = True
            elif not cw & c.CW_NEW_SET_POINT:
                self._ack = False
        elif self._mode == c.MODE_CYCLIC_SYNC_POSITION:
            self._target = float(self._demand_counts)

    # -- model -----------------------------------------------------------------------
    def _advance(self) -> None:
        now = self._clock()
        dt = now - self._t
        self._t = now
        if dt > 0 and self._state is State.OPERATION_ENABLED and not self._halt:
            self._pos = self._target + (self._pos - self._target) * math.exp(-dt / self.tau_s)

    def _torque_Nm(self) -> float:
        return self._load_torque_Nm if self._state in _POWERED else 0.0

    def _statusword(self) -> int:
        sw = c.STATE_BITS[self._state] | c.SW_REMOTE
        if self._state in _POWERED or self._state is State.SWITCHED_ON:
            sw |= c.SW_VOLTAGE_ENABLED
        if abs(self._pos - self._target) <= self.position_window_counts or self._halt:
            sw |= c.SW_TARGET_REACHED
        if self._ack:
            sw |= c.SW_SET_POINT_ACK
        return sw

    def _live_value(self, index: int) -> int:
        with self._lock:
            self._advance()
            if index == c.STATUSWORD:
                return self._statusword()
            if index == c.POSITION_ACTUAL:
                return _clamp_i32(round(self._pos))
            if index == c.TORQUE_ACTUAL:
                return _clamp_i16(round(self._torque_Nm() * 1e6 / self._rated_torque_mNm))
            if index == c.CURRENT_ACTUAL:
                amps = self._torque_Nm() / self.torque_constant_Nm_per_A
                return _clamp_i16(round(amps * 1e6 / self._rated_current_mA))
            if index == c.MODES_DISPLAY or index == c.MODES_OF_OPERATION:
                return self._mode
            if index == c.ERROR_CODE:
                return self._error_code
            if index == c.CONTROLWORD:
                return self._controlword
            if index == c.TARGET_POSITION:
                return self._demand_counts
        raise KeyError(index)


def _clamp_i16(v: int) -> int:
    return max(-32768, min(32767, v))


def _clamp_i32(v: int) -> int:
    return max(-(2**31), min(2**31 - 1, v))


class SimDriveBus:
    """Several :class:`SimDrive` nodes on one python-can bus (by default ``virtual``).

    node_ids: the drives' node IDs; kwargs go to every SimDrive.
    """

    def __init__(
        self,
        node_ids: Iterable[int],
        *,
        channel: str = "cathsense-sim",
        interface: str = "virtual",
        **drive_kwargs: Any,
    ) -> None:
        ids = list(node_ids)
        if len(set(ids)) != len(ids):
            raise ValueError(f"node_ids: duplicate node IDs in {ids}")
        self.channel = channel
        self.interface = interface
        self.drives: dict[int, SimDrive] = {i: SimDrive(i, **drive_kwargs) for i in ids}
        self.network: Any = None

    def start(self) -> SimDriveBus:
        canopen = c._import_canopen()
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05  # quick shutdown
        self.network.connect(interface=self.interface, channel=self.channel)
        for drive in self.drives.values():
            drive.attach(self.network)
        return self

    def stop(self) -> None:
        if self.network is not None:
            for drive in self.drives.values():
                if drive.node is not None:
                    drive.node.nmt.stop_heartbeat()
            self.network.disconnect()
            self.network = None

    def __enter__(self) -> SimDriveBus:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


__all__ = ["SimDrive", "SimDriveBus"]
