"""Per-drive SDO procedures of the canopen backend: what ``open()`` configures and how
``enable()`` brings one CiA 402 drive to operation enabled. Every failure is a
RobotBackendError naming the step, drive and object (:mod:`.sdo_errors`)."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot.base import RobotBackendError
from cathsense.devices.robot.canopen_config import HOST_LOSS_ACTIONS, CanopenConfig
from cathsense.devices.robot.cia402 import State
from cathsense.devices.robot.sdo_errors import DriveSdo
from cathsense.robot import Robot


@dataclass
class Drive:
    """One drive: its node, SDO access, and the latest feedback (guarded by the
    backend's lock)."""

    node: Any
    sdo: DriveSdo
    node_id: int
    unit: int  # 0-based
    cable: int  # 0-based
    sign: int
    cob_rpdo: int = 0
    cob_tpdo: int = 0
    statusword: int = 0
    counts: int = 0
    torque_raw: int = 0
    t_s: float = -math.inf  # arrival time of the last TPDO
    heartbeat_t_s: float = -math.inf
    torque_scale: float = 0.0  # N·m per raw unit
    pp_phase: int = 0  # 0: ack low seen, 1: bit 4 high sent, 2: bit 4 low sent after ack
    csp_sent: deque[tuple[float, int]] = field(default_factory=deque)  # (time, target)

    @property
    def label(self) -> str:
        return f"unit {self.unit + 1} cable {self.cable + 1} (node {self.node_id})"


class DriveProcedures:
    """The SDO sequences for one configuration.

    config: the backend's settings; robot: for the torque constant (or None);
    canopen: the canopen module; clock: monotonic time in s.
    """

    def __init__(
        self,
        config: CanopenConfig,
        robot: Robot | None,
        canopen: Any,
        clock: Callable[[], float],
    ) -> None:
        self.config = config
        self.robot = robot
        self._canopen = canopen
        self._clock = clock

    def setup(self, d: Drive) -> None:
        """Everything ``open()`` writes to one drive, in pre-operational."""
        cfg = self.config
        s = d.sdo
        dev = s.read(c.DEVICE_TYPE, step="open")
        if dev & 0xFFFF != c.CIA402_PROFILE:
            raise RobotBackendError(
                f"open: {d.label}: device type 0x1000 = 0x{dev:08X} is not a CiA 402 drive "
                f"(profile 0x{dev & 0xFFFF:04X}, expected 0x{c.CIA402_PROFILE:04X})"
            )
        d.torque_scale = self.torque_scale(d)
        self.set_mode(d)
        if cfg.sync_period_s is not None:
            value, exp = c.interpolation_period(cfg.sync_period_s)
            if cfg.mode == "csp":
                s.write(c.INTERPOLATION_PERIOD, value, 1, step="open: interpolation period")
                s.write(c.INTERPOLATION_PERIOD, exp, 2, step="open: interpolation period")
            if cfg.sync_producer:
                period_us = round(cfg.sync_period_s * 1e6)
                s.write(c.COMM_CYCLE_PERIOD_US, period_us, step="open: SYNC period")
        self.configure_pdos(d)
        s.write(c.PRODUCER_HEARTBEAT_MS, cfg.heartbeat_ms, step="open: drive heartbeat")
        code = HOST_LOSS_ACTIONS[cfg.host_loss_action][0]
        s.write(c.ABORT_CONNECTION_OPTION, code, step="open: host-loss reaction")
        if cfg.host_heartbeat_ms:
            entry = cfg.host_node_id << 16 | cfg.host_heartbeat_timeout_ms
            s.write(c.CONSUMER_HEARTBEAT, entry, 1, step="open: host heartbeat watch")

    def set_mode(self, d: Drive) -> None:
        pp = self.config.mode == "pp"
        want = c.MODE_PROFILE_POSITION if pp else c.MODE_CYCLIC_SYNC_POSITION
        name = "profile position" if pp else "cyclic synchronous position"
        d.sdo.write(c.MODES_OF_OPERATION, want, step=f"open: mode {name}")
        deadline = self._clock() + self.config.state_timeout_s
        while True:  # a drive switches on its own cycle: give it state_timeout_s
            got = d.sdo.read(c.MODES_DISPLAY, step="open: mode read-back")
            if got == want:
                return
            if self._clock() > deadline:
                raise RobotBackendError(
                    f"open: {d.label}: modes of operation display 0x6061 reads {got} "
                    f"{self.config.state_timeout_s} s after writing 0x6060 = {want} ({name}): "
                    "the drive accepted the mode but did not switch (see its manual: mode "
                    "support, local control, drive configuration)"
                )
            time.sleep(0.002)

    def torque_scale(self, d: Drive) -> float:
        cfg = self.config
        if cfg.torque_source == "torque":
            rated = cfg.rated_torque_Nm
            if rated is None:
                raw = d.sdo.read(c.RATED_TORQUE_MNM, step="open: rated torque")
                if raw <= 0:
                    raise RobotBackendError(
                        f"open: {d.label}: rated torque 0x6076 reads {raw} mN·m; set it on "
                        "the drive or give rated_torque_Nm"
                    )
                rated = raw / 1000.0
            return float(rated) / 1000.0
        kt = cfg.torque_constant_Nm_per_A
        if kt is None and self.robot is not None:
            kt = self.robot.actuation.torque_constant_Nm_per_A
        if not kt:
            raise RobotBackendError(
                "torque_constant_Nm_per_A: needed for torque_source='current' (config or robot)"
            )
        amps = cfg.rated_current_A
        if amps is None:
            raw = d.sdo.read(c.RATED_CURRENT_MA, step="open: rated current")
            if raw <= 0:
                raise RobotBackendError(
                    f"open: {d.label}: rated current 0x6075 reads {raw} mA; set it on the "
                    "drive or give rated_current_A"
                )
            amps = raw / 1000.0
        return float(amps) / 1000.0 * float(kt)

    def pdo_numbers(self, d: Drive) -> list[int]:
        """PDO numbers (1-based) whose communication records the drive may have."""
        od = d.node.object_dictionary
        found = {i - c.RPDO_COMM + 1 for i in od if c.RPDO_COMM <= i < c.RPDO_COMM + 0x200}
        found |= {i - c.TPDO_COMM + 1 for i in od if c.TPDO_COMM <= i < c.TPDO_COMM + 0x200}
        return sorted(found) if found else list(range(1, c.N_DEFAULT_PDOS + 1))

    def configure_pdos(self, d: Drive) -> None:
        step = "open: PDO setup"
        # Every other PDO off: a drive's default TPDOs would eat the bus budget.
        for n in self.pdo_numbers(d):
            if n == 1:
                continue
            for comm in (c.RPDO_COMM + n - 1, c.TPDO_COMM + n - 1):
                cob = d.sdo.read(comm, 1, step=step, missing_ok=True)
                if cob is not None and not cob & c.PDO_INVALID:
                    d.sdo.write(comm, cob | c.PDO_INVALID, 1, step=step)
        pp = self.config.mode == "pp"
        torque = c.TORQUE_ACTUAL if self.config.torque_source == "torque" else c.CURRENT_ACTUAL
        d.cob_rpdo = self.map_pdo(
            d,
            c.RPDO_COMM,
            0x200 + d.node_id,
            255 if pp else 1,  # csp: the target takes effect on the next SYNC
            ((c.CONTROLWORD, 16), (c.TARGET_POSITION, 32)),
        )
        d.cob_tpdo = self.map_pdo(
            d,
            c.TPDO_COMM,
            0x180 + d.node_id,
            1,
            ((c.STATUSWORD, 16), (c.POSITION_ACTUAL, 32), (torque, 16)),
        )

    def map_pdo(
        self, d: Drive, comm: int, cob: int, trans_type: int, objects: tuple[tuple[int, int], ...]
    ) -> int:
        """Map ``objects`` ((index, bits), sub-index 0) in the CiA 301 order: disable the
        PDO, clear the count, map, set the count, enable. Returns the COB-ID."""
        step = "open: PDO mapping"
        mapping = comm + (c.RPDO_MAP - c.RPDO_COMM)
        current = d.sdo.read(comm, 1, step=step)
        d.sdo.write(comm, current | c.PDO_INVALID, 1, step=step)
        d.sdo.write(comm, trans_type, 2, step=step)
        d.sdo.write(mapping, 0, 0, step=step)
        for k, (index, bits) in enumerate(objects, start=1):
            d.sdo.write(mapping, index << 16 | bits, k, step=step)
        d.sdo.write(mapping, len(objects), 0, step=step)
        d.sdo.write(comm, cob, 1, step=step)
        return cob

    def enable(self, d: Drive) -> tuple[int, int]:
        """Fault reset if needed, target := actual, then on to operation enabled.
        Returns (position actual, statusword)."""
        s = d.sdo
        state = c.decode_state(s.read(c.STATUSWORD, step="enable"))
        if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            s.write(c.CONTROLWORD, 0, step="enable: fault reset")
            s.write(c.CONTROLWORD, c.CMD_FAULT_RESET, step="enable: fault reset")
            try:
                self.wait_state(d, (State.SWITCH_ON_DISABLED,), "fault reset")
            except RobotBackendError as exc:
                code = s.read(c.ERROR_CODE, step="enable: fault reset", missing_ok=True)
                desc = self._canopen.emcy.EmcyError(code or 0, 0, b"", 0.0).get_desc()
                raise RobotBackendError(
                    f"{exc}: the drive refuses the fault reset while the cause remains "
                    f"(error code 0x603F = 0x{code or 0:04X} {desc})".rstrip()
                ) from None
            s.write(c.CONTROLWORD, 0, step="enable: fault reset")
        counts = s.read(c.POSITION_ACTUAL, step="enable")
        s.write(c.TARGET_POSITION, counts, step="enable")
        state = c.decode_state(s.read(c.STATUSWORD, step="enable"))
        if state is State.QUICK_STOP_ACTIVE:
            s.write(c.CONTROLWORD, c.CMD_ENABLE_OPERATION, step="enable")
        elif state is not State.OPERATION_ENABLED:
            s.write(c.CONTROLWORD, c.CMD_SHUTDOWN, step="enable: shutdown")
            self.wait_state(d, (State.READY_TO_SWITCH_ON,), "shutdown")
            s.write(c.CONTROLWORD, c.CMD_SWITCH_ON, step="enable: switch on")
            self.wait_state(d, (State.SWITCHED_ON,), "switch on")
            s.write(c.CONTROLWORD, c.CMD_ENABLE_OPERATION, step="enable: enable operation")
        else:
            s.write(c.CONTROLWORD, c.CMD_ENABLE_OPERATION, step="enable")  # clears halt
        sw = self.wait_state(d, (State.OPERATION_ENABLED,), "enable operation")
        return counts, sw

    def wait_state(self, d: Drive, wanted: tuple[State, ...], step: str) -> int:
        deadline = self._clock() + self.config.state_timeout_s
        while True:
            sw = d.sdo.read(c.STATUSWORD, step=f"enable: {step}")
            state = c.decode_state(sw)
            if state in wanted:
                return sw
            if self._clock() > deadline:
                raise RobotBackendError(
                    f"enable: {d.label} did not reach '{wanted[0].value}' after {step} "
                    f"(state '{state.value}', statusword 0x{sw:04X})"
                )
            time.sleep(0.001)


__all__ = ["Drive", "DriveProcedures"]
