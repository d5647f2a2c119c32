"""PDO parameters of the simulated drive, with the CiA 301 rules a strict device enforces
(§7.5.2.35–38): the COB-ID may not change while the PDO exists; the mapping may change
only while the PDO does not exist and its count is 0 (the order: disable PDO, clear
count, map, set count, enable); only existing, PDO-mappable objects of matching length,
at most 64 bits. Violations raise ``canopen.SdoAbortedError`` with the standard code,
which the SDO server sends as an abort.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cathsense.devices.robot import cia402 as c

ABORT_UNSUPPORTED_ACCESS = 0x06010000
ABORT_NOT_IN_OD = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_PARAMETER_INCOMPATIBLE = 0x06040043
ABORT_INVALID_VALUE = 0x06090030
ABORT_NO_SUBINDEX = 0x06090011


@dataclass
class PdoSlot:
    """One PDO: communication record (0x1400/0x1800 + n − 1) and mapping (0x1600/0x1A00).

    receive: True for an RPDO. cob_id includes bit 31 (not valid) as written.
    entries: mapping entries 1…8 as written (index << 16 | sub << 8 | bits).
    """

    receive: bool
    number: int
    cob_id: int
    trans_type: int
    inhibit_100us: int = 0
    event_timer_ms: int = 0
    count: int = 0
    entries: list[int] = field(default_factory=lambda: [0] * 8)
    next_event_s: float = 0.0
    syncs: int = 0  # SYNCs since the last transmission (types 2…240)

    @property
    def valid(self) -> bool:
        return not self.cob_id & c.PDO_INVALID

    @property
    def can_id(self) -> int:
        return self.cob_id & 0x7FF

    def mapped(self) -> list[tuple[int, int, int]]:
        """(index, subindex, bits) of the mapped objects, in order."""
        return [(e >> 16, (e >> 8) & 0xFF, e & 0xFF) for e in self.entries[: self.count]]

    @property
    def n_bytes(self) -> int:
        return sum(bits for _, _, bits in self.mapped()) // 8


def _abort(code: int) -> Exception:
    error: type[Exception] = c.import_canopen().SdoAbortedError
    return error(code)


def _od_variable(od: Any, index: int, subindex: int) -> Any:
    if index not in od:
        raise _abort(ABORT_NOT_IN_OD)
    obj = od[index]
    if hasattr(obj, "subindices"):
        if subindex not in obj:
            raise _abort(ABORT_NOT_IN_OD)
        obj = obj[subindex]
    return obj


def read_value(slot: PdoSlot, mapping: bool, subindex: int) -> int:
    """The value of sub-index ``subindex`` of the slot's communication (mapping=False) or
    mapping record."""
    if mapping:
        if subindex == 0:
            return slot.count
        if 1 <= subindex <= 8:
            return slot.entries[subindex - 1]
        raise _abort(ABORT_NO_SUBINDEX)
    values = {0: 5, 1: slot.cob_id, 2: slot.trans_type, 3: slot.inhibit_100us}
    values[5] = slot.event_timer_ms
    if subindex not in values:
        raise _abort(ABORT_NO_SUBINDEX)
    return values[subindex]


def write_value(slot: PdoSlot, mapping: bool, subindex: int, value: int, od: Any) -> None:
    """Apply an SDO write to the slot, or raise SdoAbortedError (module docstring)."""
    if mapping:
        _write_mapping(slot, subindex, value, od)
        return
    if subindex == 1:
        if slot.valid and not value & c.PDO_INVALID and (value & 0x7FF) != slot.can_id:
            raise _abort(ABORT_INVALID_VALUE)  # COB-ID change while the PDO exists
        if not value & c.PDO_INVALID and slot.count and slot.n_bytes > 8:
            raise _abort(ABORT_PDO_LENGTH)
        slot.cob_id = value
    elif subindex == 2:
        reserved = range(241, 254) if slot.receive else range(241, 252)
        if value in reserved:
            raise _abort(ABORT_INVALID_VALUE)
        slot.trans_type = value
    elif subindex == 3:
        if slot.valid:
            raise _abort(ABORT_INVALID_VALUE)  # inhibit time only while not valid
        slot.inhibit_100us = value
    elif subindex == 5:
        slot.event_timer_ms = value
    else:
        raise _abort(ABORT_NO_SUBINDEX)


def _write_mapping(slot: PdoSlot, subindex: int, value: int, od: Any) -> None:
    if slot.valid:
        raise _abort(ABORT_UNSUPPORTED_ACCESS)  # step 1 (disable the PDO) skipped
    if subindex == 0:
        if value > 8:
            raise _abort(ABORT_PDO_LENGTH)
        entries = slot.entries[:value]
        if any(e == 0 for e in entries):
            raise _abort(ABORT_PARAMETER_INCOMPATIBLE)  # counting unset entries
        if sum(e & 0xFF for e in entries) > 64:
            raise _abort(ABORT_PDO_LENGTH)
        slot.count = value
        return
    if not 1 <= subindex <= 8:
        raise _abort(ABORT_NO_SUBINDEX)
    if slot.count != 0:
        raise _abort(ABORT_UNSUPPORTED_ACCESS)  # step 2 (clear the count) skipped
    if value:
        index, sub, bits = value >> 16, (value >> 8) & 0xFF, value & 0xFF
        var = _od_variable(od, index, sub)
        if not var.pdo_mappable:
            raise _abort(ABORT_NOT_MAPPABLE)
        if (slot.receive and not var.writable) or (not slot.receive and not var.readable):
            raise _abort(ABORT_NOT_MAPPABLE)
        if bits != len(var):
            raise _abort(ABORT_PARAMETER_INCOMPATIBLE)
    slot.entries[subindex - 1] = value


def default_slots(node_id: int) -> dict[tuple[bool, int], PdoSlot]:
    """RPDO1…4 and TPDO1…4 of the predefined connection set, not valid, no mapping."""
    out: dict[tuple[bool, int], PdoSlot] = {}
    for n in range(1, c.N_DEFAULT_PDOS + 1):
        base = 0x100 * (n - 1) + node_id
        out[True, n] = PdoSlot(True, n, c.PDO_INVALID | (0x200 + base), 255)
        out[False, n] = PdoSlot(False, n, c.PDO_INVALID | (0x180 + base), 1)
    return out


def slot_for(index: int) -> tuple[bool, int, bool] | None:
    """(receive, PDO number, is mapping record) for a PDO parameter index, else None."""
    for base, receive, mapping in (
        (c.RPDO_COMM, True, False),
        (c.RPDO_MAP, True, True),
        (c.TPDO_COMM, False, False),
        (c.TPDO_MAP, False, True),
    ):
        if base <= index < base + 0x200:
            return receive, index - base + 1, mapping
    return None


__all__ = ["PdoSlot", "default_slots", "read_value", "slot_for", "write_value"]
