"""A simulated CiA 402 position drive (the device side), for python-can's ``virtual`` bus.

Each :class:`SimDrive` is a ``canopen.LocalNode`` with the object dictionary of
:func:`cathsense.devices.robot.cia402.build_object_dictionary`, strict where CiA 301/402
are strict, so that a host that gets a detail wrong fails here as on a real drive:

- NMT slave: boot-up, producer heartbeat (0x1017); PDOs only in Operational.
- SDO aborts: missing objects or sub-indices (0x06020000 / 0x06090011; ``omit_objects``
  drops objects), read-only writes, unsupported modes (0x06090030), controlword writes
  under local control (0x08000021, ``local_control``).
- PDO parameters by the CiA 301 rules (:mod:`.drive_sim_pdo`): mapping changes only in
  the standard order, only mappable objects (``unmappable`` removes some).
  Asynchronous RPDOs (type 254/255) act on receipt, synchronous ones (0…240) at the next
  SYNC, newest wins; TPDOs on SYNC (types 1…240) or on their event timer (254/255).
- The CiA 402 power state machine on controlword 0x6040 / statusword 0x6041: every
  state change takes ``state_delay_s``; a command that arrives before the previous change
  completed acts on the state still shown. Fault reset is refused while the cause remains
  (:meth:`SimDrive.inject_fault` with ``persistent=True`` until
  :meth:`SimDrive.clear_fault_cause`).
- Profile position (0x6060 = 1): a rising edge of bit 4 latches 0x607A, acknowledged
  in statusword bit 12 until bit 4 falls. Cyclic synchronous position (8): the target
  follows 0x607A at every SYNC; :attr:`SimDrive.csp_steps` records each SYNC's step.
- Heartbeat consumer 0x1016: when a watched node's heartbeat stops, EMCY 0x8130, the
  abort connection option 0x6007 (1 fault, 2 disable voltage, 3 quick stop) and NMT
  pre-operational (0x1029 default).
- A first-order position response (time constant ``tau_s``, closed form), a settable
  load torque (0x6077 ‰ of 0x6076, 0x6078 ‰ of 0x6075 through K_t).
- ``quirks``, behaviours of real drives (:data:`QUIRKS`).

    with SimDriveBus([1, 2, 3], channel="test") as bus:   # the drives
        ...                                                 # host connects to "test"
        bus.drives[2].load_torque_Nm = 0.02
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from types import TracebackType
from typing import Any

from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot import drive_sim_pdo as pdo
from cathsense.devices.robot.cia402 import State
from cathsense.devices.robot.drive_sim_axis import LIVE_OBJECTS, Cia402Axis

_SYNC_COB_ID = 0x80
_EMCY_HEARTBEAT = 0x8130  # life guard / heartbeat error
_EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error

#: Vendor behaviours a SimDrive can be given (``quirks=``), name -> what it does.
QUIRKS: dict[str, str] = {
    "mode_not_switched": "accepts 0x6060 but 0x6061 keeps showing the old mode",
    "default_tpdo2": "boots with TPDO2 (statusword + position) valid on a 10 ms timer",
    "newest_rpdo_per_sync": "applies only the newest asynchronous RPDO before each SYNC",
}


class SimDrive(Cia402Axis):
    """Device side of one CiA 402 drive (see the module docstring).

    node_id: CANopen node ID 1…127.
    tau_s: time constant of the first-order position response.
    start_counts: initial position actual value.
    rated_torque_mNm, rated_current_mA: the drive's 0x6076 / 0x6075.
    torque_constant_Nm_per_A: for current actual 0x6078 = τ / K_t.
    clock: monotonic time source in s (tests may pass a fake one).
    state_delay_s: duration of every power-state and mode change.
    supported_modes: modes 0x6060 accepts (others abort 0x06090030).
    omit_objects / unmappable: object indices absent / not PDO-mappable on this drive.
    local_control: controlword writes over SDO abort 0x08000021.
    quirks: names from :data:`QUIRKS`.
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
        state_delay_s: float = 0.003,
        supported_modes: Iterable[int] = (c.MODE_PROFILE_POSITION, c.MODE_CYCLIC_SYNC_POSITION),
        omit_objects: Iterable[int] = (),
        unmappable: Iterable[int] = (),
        local_control: bool = False,
        quirks: Iterable[str] = (),
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node_id: must be 1…127, got {node_id}")
        self.quirks = frozenset(quirks)
        unknown = sorted(self.quirks - set(QUIRKS))
        if unknown:
            raise ValueError(f"quirks: unknown {', '.join(unknown)} (known: {', '.join(QUIRKS)})")
        super().__init__(
            tau_s=tau_s,
            start_counts=start_counts,
            rated_torque_mNm=rated_torque_mNm,
            rated_current_mA=rated_current_mA,
            torque_constant_Nm_per_A=torque_constant_Nm_per_A,
            clock=clock,
            state_delay_s=state_delay_s,
            mode_switches="mode_not_switched" not in self.quirks,
        )
        self.node_id = node_id
        self.supported_modes = frozenset(supported_modes)
        self.local_control = local_control
        self._od = c.build_object_dictionary(
            node_id,
            rated_torque_mNm=rated_torque_mNm,
            rated_current_mA=rated_current_mA,
            omit=omit_objects,
            unmappable=unmappable,
        )
        self.node: Any = None
        self._network: Any = None
        self._silent = False
        self._slots = pdo.default_slots(node_id)
        self._rpdo_pending: dict[int, bytes] = {}
        self._consumers: dict[int, tuple[int, int]] = {}  # 0x1016 sub -> (node, ms)
        self._last_heartbeat: dict[int, float | None] = {}
        self._last_sync = -math.inf
        self.abort_connection_option = c.ABORT_FAULT
        if "default_tpdo2" in self.quirks:
            tp2 = self._slots[False, 2]
            tp2.cob_id, tp2.trans_type, tp2.event_timer_ms = 0x280 + node_id, 255, 10
            tp2.entries[:2] = [c.STATUSWORD << 16 | 16, c.POSITION_ACTUAL << 16 | 32]
            tp2.count = 2
        #: what the simulation saw, for tests
        self.syncs_seen = 0
        self.sync_times: deque[float] = deque(maxlen=1000)
        self.tpdos_sent: dict[int, int] = {}  # TPDO number -> frames sent
        self.host_losses = 0
        self.sdo_writes: dict[tuple[int, int], int] = {}  # last accepted SDO value

    @property
    def nmt_state(self) -> str:
        return str(self.node.nmt.state) if self.node is not None else "INITIALISING"

    def inject_fault(
        self, code: int = 0x8611, register: int = 0x21, persistent: bool = False
    ) -> None:
        """Enter FAULT (power stage off) and send an EMCY with ``code`` (default 0x8611,
        following error) and error ``register`` (bit 0: generic error). ``persistent``:
        the cause remains (fault reset refused) until :meth:`clear_fault_cause`."""
        self._enter_fault(code, persistent)
        if self.node is not None:
            self.node.emcy.send(code, register)

    def _fault_cleared(self) -> None:
        if self.node is not None:
            self.node.emcy.reset()

    def send_emcy(self, code: int, register: int) -> None:
        """Send an EMCY without changing state (a warning, if ``register`` bit 0 is 0)."""
        self.node.emcy.send(code, register)

    def go_silent(self) -> None:
        """Stop answering and sending anything (the node vanishes from the bus)."""
        self._silent = True
        if self.node is not None:
            self.node.nmt.stop_heartbeat()
            self._network.unsubscribe(0x600 + self.node_id, self.node.sdo.on_request)

    # -- network ---------------------------------------------------------------------
    def attach(self, network: Any) -> None:
        """Create the LocalNode on ``network`` (a connected canopen.Network) and boot it."""
        self._network = network
        self.node = network.create_node(self.node_id, self._od)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_sdo_write)
        network.subscribe(_SYNC_COB_ID, self._on_sync)
        for slot in self._slots.values():
            if slot.receive and slot.valid:
                network.subscribe(slot.can_id, self._on_rpdo_frame)
        self.node.nmt.send_command(0x81)  # reset: sends the boot-up message
        self.node.nmt.send_command(0x80)  # pre-operational: starts the heartbeat if set

    def _operational(self) -> bool:
        return not self._silent and self.node.nmt.state == "OPERATIONAL"

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        now = self._clock()
        with self._lock:
            self.syncs_seen += 1
            gap, self._last_sync = now - self._last_sync, now
            self.sync_times.append(now)
            if not self._operational():
                return
            for n, frame in sorted(self._rpdo_pending.items()):
                self._apply_rpdo(self._slots[True, n], frame)
            self._rpdo_pending.clear()
            self._advance()
            if (
                self._mode_display == c.MODE_CYCLIC_SYNC_POSITION
                and self._state is State.OPERATION_ENABLED
                and not self._halt
            ):
                step = abs(self._demand_counts - self._target)
                self.csp_steps.append((gap, step))
                self._target = float(self._demand_counts)
            due = []
            for slot in self._slots.values():
                if slot.receive or not slot.valid or not 1 <= slot.trans_type <= 240:
                    continue
                slot.syncs += 1
                if slot.syncs >= slot.trans_type:
                    slot.syncs = 0
                    due.append(slot)
        for slot in due:
            self._transmit(slot)

    def _transmit(self, slot: pdo.PdoSlot) -> None:
        data = b"".join(
            self._od_var(index, sub).encode_raw(self._live_value(index))
            for index, sub, _ in slot.mapped()
        )
        self.tpdos_sent[slot.number] = self.tpdos_sent.get(slot.number, 0) + 1
        self._network.send_message(slot.can_id, data)

    def _on_rpdo_frame(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self._lock:
            if not self._operational():
                return
            for slot in self._slots.values():
                if not (slot.receive and slot.valid and slot.can_id == can_id):
                    continue
                if len(data) < slot.n_bytes:
                    self.node.emcy.send(_EMCY_PDO_LENGTH, 0x11)
                    return
                synchronous = slot.trans_type <= 240
                if synchronous or "newest_rpdo_per_sync" in self.quirks:
                    self._rpdo_pending[slot.number] = bytes(data)  # newest wins
                else:
                    self._apply_rpdo(slot, bytes(data))

    def _apply_rpdo(self, slot: pdo.PdoSlot, data: bytes) -> None:
        values = []
        offset = 0
        for index, sub, bits in slot.mapped():
            var = self._od_var(index, sub)
            values.append((index, int(var.decode_raw(data[offset : offset + bits // 8]))))
            offset += bits // 8
        # Objects first, the controlword last: its edges act on the new values.
        for index, value in sorted(values, key=lambda iv: iv[0] == c.CONTROLWORD):
            self._write(index, value)

    def _od_var(self, index: int, sub: int) -> Any:
        obj = self._od[index]
        return obj[sub] if hasattr(obj, "subindices") else obj

    def _on_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self._lock:
            self._last_heartbeat[can_id - 0x700] = self._clock()

    def tick(self) -> None:
        """Timers: state changes, heartbeat consumers, event-timer TPDOs (called by
        :class:`SimDriveBus` every few ms)."""
        if self.node is None or self._silent:
            return
        now = self._clock()
        due = []
        with self._lock:
            self._advance()
            for node, ms in self._consumers.values():
                last = self._last_heartbeat.get(node)
                if ms and last is not None and now - last > ms / 1000.0:
                    self._last_heartbeat[node] = None  # re-armed by the next heartbeat
                    self._host_lost()
            if self._operational():
                for slot in self._slots.values():
                    if slot.receive or not slot.valid or slot.trans_type < 254:
                        continue
                    if slot.event_timer_ms and now >= slot.next_event_s:
                        slot.next_event_s = now + slot.event_timer_ms / 1000.0
                        due.append(slot)
        for slot in due:
            self._transmit(slot)

    def _host_lost(self) -> None:
        self.host_losses += 1
        self.node.emcy.send(_EMCY_HEARTBEAT, 0x11)
        action = self.abort_connection_option
        if action == c.ABORT_FAULT:
            self._state, self._pending, self._error_code = State.FAULT, None, _EMCY_HEARTBEAT
        elif action == c.ABORT_DISABLE_VOLTAGE:
            self._apply_controlword(c.CMD_DISABLE_VOLTAGE)
        elif action == c.ABORT_QUICK_STOP:
            self._apply_controlword(c.CMD_QUICK_STOP)
        self.node.nmt.state = "PRE-OPERATIONAL"  # 0x1029:01 = 0 (the default)

    # -- object dictionary -----------------------------------------------------------
    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        where = pdo.slot_for(index)
        if where is not None:
            receive, n, mapping = where
            return pdo.read_value(self._slots[receive, n], mapping, subindex)
        if index == c.ABORT_CONNECTION_OPTION:
            return self.abort_connection_option
        if index in LIVE_OBJECTS:
            return self._live_value(index)
        return None

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = int(od.decode_raw(data))
        with self._lock:
            where = pdo.slot_for(index)
            if where is not None:
                receive, n, mapping = where
                slot = self._slots[receive, n]
                was = slot.valid
                pdo.write_value(slot, mapping, subindex, value, self._od)
                if receive and slot.valid != was:
                    if slot.valid:
                        self._network.subscribe(slot.can_id, self._on_rpdo_frame)
                    else:
                        self._network.unsubscribe(slot.can_id, self._on_rpdo_frame)
            elif index == c.CONTROLWORD and self.local_control:
                raise c.import_canopen().SdoAbortedError(0x08000021)
            elif index == c.MODES_OF_OPERATION and value not in self.supported_modes:
                raise c.import_canopen().SdoAbortedError(pdo.ABORT_INVALID_VALUE)
            elif index == c.CONSUMER_HEARTBEAT and subindex >= 1:
                node, ms = (value >> 16) & 0x7F, value & 0xFFFF
                old = self._consumers.get(subindex)
                if old is not None and old[0] and old[0] != node:
                    self._network.unsubscribe(0x700 + old[0], self._on_heartbeat)
                if (old is None or old[0] != node) and node:
                    self._network.subscribe(0x700 + node, self._on_heartbeat)
                self._consumers[subindex] = (node, ms)
                self._last_heartbeat.setdefault(node, None)  # watched from the first one
            elif index == c.ABORT_CONNECTION_OPTION:
                self.abort_connection_option = value
            elif index in (c.CONTROLWORD, c.MODES_OF_OPERATION, c.TARGET_POSITION):
                self._write(index, value)
            self.sdo_writes[index, subindex] = value


class SimDriveBus:
    """Several :class:`SimDrive` nodes on one python-can bus (by default ``virtual``).

    node_ids: the drives' node IDs; tick_s: period of the drives' timers (heartbeat
    consumer, event-timer TPDOs); per_drive: node ID -> SimDrive kwargs for that drive
    only (e.g. ``{12: {"quirks": ["mode_not_switched"]}}``); kwargs go to every SimDrive.
    """

    def __init__(
        self,
        node_ids: Iterable[int],
        *,
        channel: str = "cathsense-sim",
        interface: str = "virtual",
        tick_s: float = 0.002,
        per_drive: Mapping[int, Mapping[str, Any]] | None = None,
        **drive_kwargs: Any,
    ) -> None:
        ids = list(node_ids)
        if len(set(ids)) != len(ids):
            raise ValueError(f"node_ids: duplicate node IDs in {ids}")
        extra = dict(per_drive or {})
        if set(extra) - set(ids):
            raise ValueError(f"per_drive: node IDs {sorted(set(extra) - set(ids))} not in {ids}")
        self.channel = channel
        self.interface = interface
        self.tick_s = tick_s
        self.drives: dict[int, SimDrive] = {
            i: SimDrive(i, **{**drive_kwargs, **extra.get(i, {})}) for i in ids
        }
        self.network: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> SimDriveBus:
        canopen = c.import_canopen()
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05  # quick shutdown
        self.network.connect(interface=self.interface, channel=self.channel)
        for drive in self.drives.values():
            drive.attach(self.network)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-drive-timers", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.tick_s):
            for drive in self.drives.values():
                drive.tick()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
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


__all__ = ["QUIRKS", "SimDrive", "SimDriveBus"]
