"""CiA 402 (drives and motion control) constants, the state machine, and the object
dictionary shared by :mod:`~cathsense.devices.robot.canopen_backend` (host side) and
:mod:`~cathsense.devices.robot.drive_sim` (device side).

The object dictionary is written in code (:func:`build_object_dictionary`) with just the
objects this project uses; a real drive's EDS can be given to the backend instead.

PDO layout (what the backend configures over SDO, and what the simulated drive obeys):

- RPDO1 (host → drive): controlword 0x6040 (u16) + target position 0x607A (i32),
  6 bytes; asynchronous (type 255) in profile position, synchronous (type 1: applied at
  the next SYNC) in cyclic synchronous position.
- TPDO1 (drive → host, synchronous, type 1: sent after every SYNC): statusword 0x6041
  (u16) + position actual 0x6064 (i32) + torque actual 0x6077 or current actual 0x6078
  (i16), 8 bytes.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import Enum
from typing import Any

from cathsense.devices.registry import import_extra

# Object indices.
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
SYNC_COB_ID = 0x1005
COMM_CYCLE_PERIOD_US = 0x1006
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT_MS = 0x1017
RPDO_COMM = 0x1400  # + n - 1 for RPDO n
RPDO_MAP = 0x1600
TPDO_COMM = 0x1800
TPDO_MAP = 0x1A00
RPDO1_COMM = RPDO_COMM
RPDO1_MAP = RPDO_MAP
TPDO1_COMM = TPDO_COMM
TPDO1_MAP = TPDO_MAP
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065
POSITION_WINDOW = 0x6067
RATED_CURRENT_MA = 0x6075
RATED_TORQUE_MNM = 0x6076
TORQUE_ACTUAL = 0x6077
CURRENT_ACTUAL = 0x6078
TARGET_POSITION = 0x607A
PROFILE_VELOCITY = 0x6081
INTERPOLATION_PERIOD = 0x60C2  # sub 1: mantissa (u8), sub 2: exponent (i8), s = m·10^e
SUPPORTED_MODES = 0x6502

CIA402_PROFILE = 0x0192  # device type 0x1000, low 16 bits
PDO_INVALID = 0x80000000  # COB-ID bit 31: the PDO does not exist
N_DEFAULT_PDOS = 4  # the predefined connection set: RPDO1…4, TPDO1…4

# Abort connection option code 0x6007 (CiA 402): the drive's reaction to a lost host
# (heartbeat consumer timeout).
ABORT_NO_ACTION = 0
ABORT_FAULT = 1
ABORT_DISABLE_VOLTAGE = 2
ABORT_QUICK_STOP = 3

#: Names of the objects this project reads or writes, for error messages: index -> name
#: (PDO parameter records are named by :func:`object_name`).
OBJECT_NAMES: dict[int, str] = {
    DEVICE_TYPE: "device type",
    ERROR_REGISTER: "error register",
    SYNC_COB_ID: "COB-ID SYNC",
    COMM_CYCLE_PERIOD_US: "communication cycle period",
    CONSUMER_HEARTBEAT: "consumer heartbeat time",
    PRODUCER_HEARTBEAT_MS: "producer heartbeat time",
    ABORT_CONNECTION_OPTION: "abort connection option code",
    ERROR_CODE: "error code",
    0x6040: "controlword",
    0x6041: "statusword",
    0x605A: "quick stop option code",
    0x6060: "modes of operation",
    0x6061: "modes of operation display",
    0x6064: "position actual value",
    0x6065: "following error window",
    0x6067: "position window",
    0x6075: "rated current",
    0x6076: "rated torque",
    0x6077: "torque actual value",
    0x6078: "current actual value",
    0x607A: "target position",
    0x6081: "profile velocity",
    INTERPOLATION_PERIOD: "interpolation time period",
    SUPPORTED_MODES: "supported drive modes",
}


def object_name(index: int, subindex: int = 0) -> str:
    """A readable name of object ``index:subindex`` ("RPDO1 mapping entry 2", "rated
    torque"), or "" if unknown."""
    for base, kind in (
        (RPDO_COMM, "RPDO"),
        (RPDO_MAP, "RPDO"),
        (TPDO_COMM, "TPDO"),
        (TPDO_MAP, "TPDO"),
    ):
        if base <= index < base + 0x200:
            n = index - base + 1
            if base in (RPDO_COMM, TPDO_COMM):
                part = {1: "COB-ID", 2: "transmission type", 3: "inhibit time", 5: "event timer"}
                return f"{kind}{n} communication {part.get(subindex, f'sub {subindex}')}"
            if subindex == 0:
                return f"{kind}{n} mapping count"
            return f"{kind}{n} mapping entry {subindex}"
    if index == INTERPOLATION_PERIOD:
        return {1: "interpolation period value", 2: "interpolation period exponent"}.get(
            subindex, OBJECT_NAMES[index]
        )
    return OBJECT_NAMES.get(index, "")


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (mantissa 1…255, exponent −6…0) representing ``period_s`` exactly, or
    ValueError (e.g. 2.5 ms → (25, −4))."""
    for exp in range(-6, 1):
        m = period_s / 10.0**exp
        if abs(m - round(m)) < 1e-6 * max(1.0, m) and 1 <= round(m) <= 255:
            return round(m), exp
    raise ValueError(
        f"sync_period_s: {period_s} s is not m·10^e s with m 1…255 (0x60C2 interpolation period)"
    )


# Modes of operation (0x6060).
MODE_PROFILE_POSITION = 1
MODE_CYCLIC_SYNC_POSITION = 8

# Controlword bits and commands (CiA 402 §8.4.1; "x" bits cleared).
CW_SWITCH_ON = 0x0001
CW_ENABLE_VOLTAGE = 0x0002
CW_QUICK_STOP = 0x0004  # active low: 0 requests a quick stop
CW_ENABLE_OPERATION = 0x0008
CW_NEW_SET_POINT = 0x0010  # pp: a rising edge latches 0x607A
CW_CHANGE_IMMEDIATELY = 0x0020  # pp: the new set-point replaces the running one
CW_RELATIVE = 0x0040
CW_FAULT_RESET = 0x0080  # rising edge
CW_HALT = 0x0100
CMD_SHUTDOWN = 0x0006
CMD_SWITCH_ON = 0x0007
CMD_ENABLE_OPERATION = 0x000F
CMD_DISABLE_VOLTAGE = 0x0000
CMD_QUICK_STOP = 0x0002
CMD_FAULT_RESET = 0x0080

# Statusword bits.
SW_READY_TO_SWITCH_ON = 0x0001
SW_SWITCHED_ON = 0x0002
SW_OPERATION_ENABLED = 0x0004
SW_FAULT = 0x0008
SW_VOLTAGE_ENABLED = 0x0010
SW_QUICK_STOP = 0x0020  # active low: 0 while a quick stop is active
SW_SWITCH_ON_DISABLED = 0x0040
SW_WARNING = 0x0080
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400
SW_SET_POINT_ACK = 0x1000  # pp
SW_FOLLOWING_ERROR = 0x2000


class State(Enum):
    """The CiA 402 power state machine's states."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


# (mask, value) → state, CiA 402 Table 30.
_STATE_PATTERNS: tuple[tuple[int, int, State], ...] = (
    (0x004F, 0x0000, State.NOT_READY_TO_SWITCH_ON),
    (0x004F, 0x0040, State.SWITCH_ON_DISABLED),
    (0x006F, 0x0021, State.READY_TO_SWITCH_ON),
    (0x006F, 0x0023, State.SWITCHED_ON),
    (0x006F, 0x0027, State.OPERATION_ENABLED),
    (0x006F, 0x0007, State.QUICK_STOP_ACTIVE),
    (0x004F, 0x000F, State.FAULT_REACTION_ACTIVE),
    (0x004F, 0x0008, State.FAULT),
)

STATE_BITS: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0023,
    State.OPERATION_ENABLED: 0x0027,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION_ACTIVE: 0x000F,
    State.FAULT: 0x0008,
}


def decode_state(statusword: int) -> State:
    """The state a statusword reports (unknown patterns read as not ready)."""
    for mask, value, state in _STATE_PATTERNS:
        if statusword & mask == value:
            return state
    return State.NOT_READY_TO_SWITCH_ON


def next_state(state: State, controlword: int) -> State:
    """The device-side transition for ``controlword`` from ``state`` (CiA 402 Fig. 13).

    Fault reset (a rising edge of bit 7) is edge-triggered and handled by the caller.
    """
    cw = controlword
    disable_voltage = not cw & CW_ENABLE_VOLTAGE
    quick_stop = (cw & (CW_ENABLE_VOLTAGE | CW_QUICK_STOP)) == CW_ENABLE_VOLTAGE
    low4 = cw & 0x000F
    shutdown = (cw & 0x0007) == CMD_SHUTDOWN
    switch_on = low4 == CMD_SWITCH_ON
    enable_op = low4 == CMD_ENABLE_OPERATION
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return state
    if disable_voltage:
        return State.SWITCH_ON_DISABLED
    if state is State.SWITCH_ON_DISABLED:
        return State.READY_TO_SWITCH_ON if shutdown else state
    if state is State.READY_TO_SWITCH_ON:
        if quick_stop:
            return State.SWITCH_ON_DISABLED
        if switch_on:
            return State.SWITCHED_ON
        if enable_op:  # 3 + 4 in one step, as most drives allow
            return State.OPERATION_ENABLED
        return state
    if state is State.SWITCHED_ON:
        if quick_stop:
            return State.SWITCH_ON_DISABLED
        if shutdown:
            return State.READY_TO_SWITCH_ON
        return State.OPERATION_ENABLED if enable_op else state
    if state is State.OPERATION_ENABLED:
        if quick_stop:
            return State.QUICK_STOP_ACTIVE
        if shutdown:
            return State.READY_TO_SWITCH_ON
        return State.SWITCHED_ON if switch_on else state
    if state is State.QUICK_STOP_ACTIVE:
        return State.OPERATION_ENABLED if enable_op else state
    return state


def import_canopen() -> Any:
    """The ``canopen`` module, or MissingExtraError naming ``cathsense[canopen]``."""
    return import_extra("canopen", "canopen", "canopen robot backend")


def build_object_dictionary(
    node_id: int = 1,
    rated_torque_mNm: int = 1000,
    rated_current_mA: int = 1000,
    heartbeat_ms: int = 0,
    omit: Iterable[int] = (),
    unmappable: Iterable[int] = (),
) -> Any:
    """A minimal CiA 402 object dictionary (a ``canopen.ObjectDictionary``).

    Defaults are the device's power-on values; ``rated_torque_mNm`` (0x6076) and
    ``rated_current_mA`` (0x6075) scale the per-mille torque/current actual values.
    ``omit``: object indices left out (a drive without them); ``unmappable``: objects
    that are normally PDO-mappable but not on this drive.
    """
    canopen = import_canopen()
    od_mod = canopen.objectdictionary
    od = od_mod.ObjectDictionary()
    skip = set(omit)
    no_map = set(unmappable)

    def var(
        name: str,
        index: int,
        dtype: int,
        access: str = "rw",
        default: int = 0,
        sub: int = 0,
        pdo: bool = False,
    ) -> Any:
        v = od_mod.ODVariable(name, index, sub)
        v.data_type = dtype
        v.access_type = access
        v.default = default
        v.pdo_mappable = pdo and index not in no_map
        return v

    def add(obj: Any) -> None:
        if obj.index not in skip:
            od.add_object(obj)

    u8, u16, u32 = od_mod.UNSIGNED8, od_mod.UNSIGNED16, od_mod.UNSIGNED32
    i8, i16, i32 = od_mod.INTEGER8, od_mod.INTEGER16, od_mod.INTEGER32

    add(var("Device type", DEVICE_TYPE, u32, "ro", 0x00020000 | CIA402_PROFILE))
    add(var("Error register", ERROR_REGISTER, u8, "ro", 0))
    add(var("COB-ID SYNC", SYNC_COB_ID, u32, "rw", 0x80))
    add(var("Communication cycle period", COMM_CYCLE_PERIOD_US, u32, "rw", 0))
    hb = od_mod.ODRecord("Consumer heartbeat time", CONSUMER_HEARTBEAT)
    hb.add_member(var("Highest sub-index supported", CONSUMER_HEARTBEAT, u8, "ro", 4, sub=0))
    for s in range(1, 5):
        hb.add_member(var(f"Consumer heartbeat time {s}", CONSUMER_HEARTBEAT, u32, "rw", 0, sub=s))
    add(hb)
    add(var("Producer heartbeat time", PRODUCER_HEARTBEAT_MS, u16, "rw", heartbeat_ms))

    def comm_record(name: str, index: int, cob_id: int, trans_type: int) -> Any:
        rec = od_mod.ODRecord(name, index)
        rec.add_member(var("Highest sub-index supported", index, u8, "ro", 5, sub=0))
        rec.add_member(var("COB-ID", index, u32, "rw", cob_id, sub=1))
        rec.add_member(var("Transmission type", index, u8, "rw", trans_type, sub=2))
        rec.add_member(var("Inhibit time", index, u16, "rw", 0, sub=3))
        rec.add_member(var("Event timer", index, u16, "rw", 0, sub=5))
        return rec

    def map_record(name: str, index: int) -> Any:
        rec = od_mod.ODRecord(name, index)
        rec.add_member(var("Number of mapped objects", index, u8, "rw", 0, sub=0))
        for s in range(1, 9):
            rec.add_member(var(f"Mapped object {s}", index, u32, "rw", 0, sub=s))
        return rec

    # Predefined connection set, disabled (bit 31) until the host configures them.
    for n in range(N_DEFAULT_PDOS):
        add(
            comm_record(
                f"RPDO{n + 1} communication",
                RPDO_COMM + n,
                PDO_INVALID | (0x200 + 0x100 * n + node_id),
                255,
            )
        )
        add(map_record(f"RPDO{n + 1} mapping", RPDO_MAP + n))
        add(
            comm_record(
                f"TPDO{n + 1} communication",
                TPDO_COMM + n,
                PDO_INVALID | (0x180 + 0x100 * n + node_id),
                1,
            )
        )
        add(map_record(f"TPDO{n + 1} mapping", TPDO_MAP + n))

    add(var("Abort connection option code", ABORT_CONNECTION_OPTION, i16, "rw", ABORT_FAULT))
    add(var("Error code", ERROR_CODE, u16, "ro", 0, pdo=True))
    add(var("Controlword", CONTROLWORD, u16, "rw", 0, pdo=True))
    add(var("Statusword", STATUSWORD, u16, "ro", 0, pdo=True))
    add(var("Quick stop option code", QUICK_STOP_OPTION, i16, "rw", 6))
    add(var("Modes of operation", MODES_OF_OPERATION, i8, "rw", 0, pdo=True))
    add(var("Modes of operation display", MODES_DISPLAY, i8, "ro", 0, pdo=True))
    add(var("Position actual value", POSITION_ACTUAL, i32, "ro", 0, pdo=True))
    add(var("Following error window", FOLLOWING_ERROR_WINDOW, u32, "rw", 0))
    add(var("Position window", POSITION_WINDOW, u32, "rw", 10))
    add(var("Rated current", RATED_CURRENT_MA, u32, "rw", rated_current_mA))
    add(var("Rated torque", RATED_TORQUE_MNM, u32, "rw", rated_torque_mNm))
    add(var("Torque actual value", TORQUE_ACTUAL, i16, "ro", 0, pdo=True))
    add(var("Current actual value", CURRENT_ACTUAL, i16, "ro", 0, pdo=True))
    add(var("Target position", TARGET_POSITION, i32, "rw", 0, pdo=True))
    add(var("Profile velocity", PROFILE_VELOCITY, u32, "rw", 0))
    ip = od_mod.ODRecord("Interpolation time period", INTERPOLATION_PERIOD)
    ip.add_member(var("Highest sub-index supported", INTERPOLATION_PERIOD, u8, "ro", 2, sub=0))
    ip.add_member(var("Interpolation time period value", INTERPOLATION_PERIOD, u8, "rw", 1, sub=1))
    ip.add_member(var("Interpolation time index", INTERPOLATION_PERIOD, i8, "rw", -3, sub=2))
    add(ip)
    supported = (1 << (MODE_PROFILE_POSITION - 1)) | (1 << (MODE_CYCLIC_SYNC_POSITION - 1))
    add(var("Supported drive modes", SUPPORTED_MODES, u32, "ro", supported))
    return od
