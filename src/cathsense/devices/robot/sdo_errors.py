"""SDO access for the canopen backend: every failure becomes a :class:`RobotBackendError`
naming the step, unit, cable, node, object (index:subindex and name) and what the CiA 301
abort code means.

:class:`DriveSdo` reads and writes objects by index with the data sizes of CiA 301/402
(so the host needs no EDS), through a python-canopen ``SdoClient``.
"""

from __future__ import annotations

from typing import Any, overload

from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot.base import RobotBackendError

#: CiA 301 SDO abort codes (§7.2.4.3.17): code -> meaning, and what to check on a drive.
ABORT_CODES: dict[int, str] = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "client/server command specifier not valid or unknown",
    0x05040002: "invalid block size",
    0x05040003: "invalid sequence number",
    0x05040004: "CRC error",
    0x05040005: "out of memory",
    0x06010000: "unsupported access to an object (e.g. PDO mapping changed while the PDO "
    "exists or its mapping count is not 0)",
    0x06010001: "attempt to read a write-only object",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist in the object dictionary (check the vendor's EDS)",
    0x06040041: "object cannot be mapped to the PDO (check PDOmapping in the EDS)",
    0x06040042: "the number and length of the objects to be mapped would exceed the PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length of service parameter too high",
    0x06070013: "data type does not match, length of service parameter too low",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter (e.g. an unsupported mode of operation)",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x06090036: "maximum value is less than minimum value",
    0x060A0023: "resource not available: SDO connection",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored to the application because of local "
    "control (the drive is under local/front-panel or another tool's control)",
    0x08000022: "data cannot be transferred or stored to the application because of the "
    "present device state",
    0x08000023: "object dictionary dynamic generation failed or no object dictionary present",
    0x08000024: "no data available",
}


_MISSING = (0x06020000, 0x06090011)


def describe_abort(code: int) -> str:
    """The meaning of SDO abort ``code`` (vendor-specific codes are named as such)."""
    return ABORT_CODES.get(code, "vendor-specific or unknown abort code (see the drive's manual)")


def _size(index: int, subindex: int) -> tuple[int, bool]:
    """(bytes, signed) of object ``index:subindex`` (CiA 301/402 data types)."""
    if c.RPDO_COMM <= index < c.RPDO_COMM + 0x200 or c.TPDO_COMM <= index < c.TPDO_COMM + 0x200:
        return {1: (4, False), 2: (1, False), 3: (2, False), 5: (2, False)}.get(
            subindex, (1, False)
        )
    if c.RPDO_MAP <= index < c.RPDO_MAP + 0x200 or c.TPDO_MAP <= index < c.TPDO_MAP + 0x200:
        return (1, False) if subindex == 0 else (4, False)
    if index == c.CONSUMER_HEARTBEAT:
        return (1, False) if subindex == 0 else (4, False)
    if index == c.INTERPOLATION_PERIOD:
        return (1, subindex == 2)
    return _SIZES.get(index, (4, False))


_SIZES: dict[int, tuple[int, bool]] = {
    c.DEVICE_TYPE: (4, False),
    c.ERROR_REGISTER: (1, False),
    c.SYNC_COB_ID: (4, False),
    c.COMM_CYCLE_PERIOD_US: (4, False),
    c.PRODUCER_HEARTBEAT_MS: (2, False),
    c.ABORT_CONNECTION_OPTION: (2, True),
    c.ERROR_CODE: (2, False),
    c.CONTROLWORD: (2, False),
    c.STATUSWORD: (2, False),
    c.QUICK_STOP_OPTION: (2, True),
    c.MODES_OF_OPERATION: (1, True),
    c.MODES_DISPLAY: (1, True),
    c.POSITION_ACTUAL: (4, True),
    c.FOLLOWING_ERROR_WINDOW: (4, False),
    c.POSITION_WINDOW: (4, False),
    c.RATED_CURRENT_MA: (4, False),
    c.RATED_TORQUE_MNM: (4, False),
    c.TORQUE_ACTUAL: (2, True),
    c.CURRENT_ACTUAL: (2, True),
    c.TARGET_POSITION: (4, True),
    c.PROFILE_VELOCITY: (4, False),
    c.SUPPORTED_MODES: (4, False),
}


def object_label(index: int, subindex: int) -> str:
    """'0x6076:00 (rated torque)'."""
    name = c.object_name(index, subindex)
    return f"0x{index:04X}:{subindex:02X}" + (f" ({name})" if name else "")


class DriveSdo:
    """SDO reads/writes of one drive; failures raise RobotBackendError.

    client: the node's python-canopen ``SdoClient``; label: "unit 1 cable 2 (node 12)";
    canopen: the canopen module (for its exception types).
    """

    def __init__(self, client: Any, label: str, canopen: Any) -> None:
        self.client = client
        self.label = label
        self._aborted = canopen.SdoAbortedError
        self._sdo_error = canopen.sdo.exceptions.SdoError

    @overload
    def read(self, index: int, subindex: int = 0, *, step: str) -> int: ...

    @overload
    def read(self, index: int, subindex: int = 0, *, step: str, missing_ok: bool) -> int | None: ...

    def read(
        self, index: int, subindex: int = 0, *, step: str, missing_ok: bool = False
    ) -> int | None:
        """The value of ``index:subindex`` as an integer; None if ``missing_ok`` and the
        drive does not have the object (abort 0x06020000 / 0x06090011)."""
        try:
            data = bytes(self.client.upload(index, subindex))
        except Exception as exc:
            if missing_ok and isinstance(exc, self._aborted) and exc.code in _MISSING:
                return None
            raise self.error(exc, "read", index, subindex, step) from None
        _, signed = _size(index, subindex)
        return int.from_bytes(data, "little", signed=signed)

    def write(self, index: int, value: int, subindex: int = 0, *, step: str) -> None:
        """Write integer ``value`` to ``index:subindex`` (expedited, sized per CiA 402)."""
        size, signed = _size(index, subindex)
        try:
            data = int(value).to_bytes(size, "little", signed=signed)
        except OverflowError:
            raise RobotBackendError(
                f"{step}: {self.label}: value {value} does not fit "
                f"{object_label(index, subindex)} ({size} bytes)"
            ) from None
        try:
            self.client.download(index, subindex, data)
        except Exception as exc:
            raise self.error(exc, f"write {value}", index, subindex, step) from None

    def error(
        self, exc: BaseException, op: str, index: int, subindex: int, step: str
    ) -> RobotBackendError:
        """The RobotBackendError for ``exc`` raised by SDO ``op`` on ``index:subindex``."""
        where = f"{step}: {self.label}: SDO {op} of {object_label(index, subindex)}"
        if isinstance(exc, self._aborted):
            code = int(exc.code)
            return RobotBackendError(f"{where} aborted with 0x{code:08X}: {describe_abort(code)}")
        if isinstance(exc, self._sdo_error):
            return RobotBackendError(
                f"{where} failed: no valid SDO answer ({exc}); the node is lost or "
                "not on the bus (check power, cable, node ID, bitrate)"
            )
        return RobotBackendError(f"{where} failed: {type(exc).__name__}: {exc}")


__all__ = ["ABORT_CODES", "DriveSdo", "describe_abort", "object_label"]
