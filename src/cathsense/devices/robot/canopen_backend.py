"""The ``canopen`` robot backend: one CiA 402 position drive (e.g. Maxon EPOS) per cable.

Needs ``pip install cathsense[canopen]`` (python-can + python-canopen), imported when
the backend is constructed. docs/canopen-bringup.md lists every object it touches.

What it does on the bus (node IDs per cable from :class:`CanopenConfig`):

- ``open()``: connect and start the host's heartbeat (0x700 + ``host_node_id``); NMT
  pre-operational; per drive over SDO: device type 0x1000 (must be CiA 402), rated
  torque 0x6076 / rated current 0x6075 unless configured (0 is refused), modes of
  operation 0x6060 (1 = profile position, 8 = cyclic synchronous position) read back on
  0x6061, in csp the interpolation period 0x60C2 (and 0x1006 when the backend is SYNC
  producer), RPDO2…4 / TPDO2…4 disabled, the PDO mapping in the CiA 301 order (see
  :mod:`~cathsense.devices.robot.cia402`), the producer heartbeat 0x1017, the abort
  connection option 0x6007 and the consumer heartbeat of the host 0x1016.
- ``enable()``: NMT start; per drive: fault reset if faulted (refused while the cause
  remains: the error names 0x603F), target := position actual (no jump), then shutdown
  → switch on → enable operation through controlword 0x6040, each step confirmed on
  statusword 0x6041 within ``state_timeout_s``; the periodic SYNC starts; then all TPDOs
  must arrive within ``feedback_timeout_s``.
- ``command(θ)``: counts = θ·counts_per_rad·polarity, one RPDO per drive. Profile
  position uses the set-point handshake: bit 4 (new set-point) goes high only once the
  drive shows statusword bit 12 (set-point acknowledge) low, and low again only once it
  shows it high, so a drive that handles only the newest frame per cycle misses none.
  Cyclic synchronous position sends a synchronous RPDO whose target moves at most
  ``csp_max_step_counts`` from every target the drive may hold in the last two SYNC
  periods. SYNC: python-can's periodic producer at ``sync_period_s`` (steady; on
  socketcan the kernel's broadcast manager), or one SYNC per command in pp without it.
- ``read()``: the latest TPDO of every drive (non-blocking; ``wait_feedback`` blocks for
  fresh ones). Torque: 0x6077 ‰ × rated torque, or 0x6078 ‰ × rated current × K_t.
- Fault reaction: a statusword fault bit, a fault EMCY (see :meth:`classify_emcy`), a
  heartbeat older than ``heartbeat_timeout_s`` or TPDOs missing for
  ``feedback_timeout_s`` holds the robot — every drive still enabled gets halt (bit 8,
  default) or quick stop with its actual position as target, through PDOs only (safe
  from the CAN receive thread) — and the first fault is reported in ``read().fault``
  until ``enable()`` succeeds. Warning EMCYs go to :attr:`CanopenRobot.warnings`.
- Host loss and ``close()``: each drive watches the host's heartbeat (0x1016) and on
  its loss executes 0x6007 = ``host_loss_action``; ``close()`` sends that same command
  (disable voltage by default: switch on disabled, power stage off), NMT
  pre-operational, clears 0x1016 (an orderly exit raises no alarm) and stops SYNC and
  the host heartbeat.

Bus budget: one RPDO per drive per command plus one TPDO per SYNC; at 1 Mbit/s nine
drives fit at ~500 Hz. A pp set-point takes two feedback round trips (handshake).

A config file section (TOML)::

    [canopen]
    interface = "socketcan"
    channel = "can0"
    bitrate = 1000000
    node_ids = [[1, 2, 3], [4, 5, 6], [7, 8, 9]]   # per unit, cables 1..3
    mode = "csp"                                    # or "pp"
    sync_period_s = 0.002                           # required for csp
    counts_per_rev = 4096                           # encoder counts per encoder turn
    encoder_ratio = 1.0                             # encoder turns per motor-angle turn
    torque_source = "torque"                        # or "current"
"""

from __future__ import annotations

import bisect
import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.devices.robot import cia402 as c
from cathsense.devices.robot.base import (
    FloatArray,
    MotorState,
    RobotBackend,
    RobotBackendError,
)
from cathsense.devices.robot.canopen_config import HOST_LOSS_ACTIONS, CanopenConfig
from cathsense.devices.robot.canopen_drive import Drive, DriveProcedures
from cathsense.devices.robot.cia402 import State
from cathsense.devices.robot.sdo_errors import DriveSdo
from cathsense.robot import Robot

_RPDO = struct.Struct("<Hi")  # controlword, target position
_TPDO = struct.Struct("<Hih")  # statusword, position actual, torque/current actual
_I32 = (-(2**31), 2**31 - 1)
_NMT_OPERATIONAL = 0x05
_EMCY_GENERIC_ERROR = 0x01  # error register bit 0: an error (not a warning) is present
_SYNC_SUPERVISION_PERIODS = 2.0  # csp: a target limits the next for this many periods


class CanopenRobot(RobotBackend):
    """CiA 402 drives through python-canopen (see the module docstring).

    robot: the robot description (unit count; torque constant for current read-out).
    config: a :class:`CanopenConfig`, a mapping (TOML table), or a TOML file path with a
        ``[canopen]`` section.
    clock: monotonic time in s for timestamps and timeouts.
    """

    interface = "canopen"

    def __init__(
        self,
        robot: Robot | None = None,
        config: CanopenConfig | Mapping[str, Any] | str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if config is None:
            raise RobotBackendError(
                "config: the canopen backend needs node IDs (a [canopen] table)"
            )
        if isinstance(config, CanopenConfig):
            cfg = config
        elif isinstance(config, Mapping):
            cfg = CanopenConfig.from_mapping(config)
        else:
            cfg = CanopenConfig.from_toml(config)
        if robot is not None and robot.n_units != cfg.n_units:
            raise ValueError(
                f"node_ids: {cfg.n_units} units configured, robot '{robot.name}' has "
                f"{robot.n_units}"
            )
        super().__init__(cfg.n_units)
        self._canopen = c.import_canopen()
        self.config = cfg
        self.robot = robot
        self._clock = clock
        self._lock = threading.RLock()
        self._feedback = threading.Condition(self._lock)
        self._procedures = DriveProcedures(cfg, robot, self._canopen, clock)
        self._drives: list[Drive] = []
        self._network: Any = None
        self._host_heartbeat: Any = None
        self._sync_running = False
        self._held = True
        self._fault: str | None = None
        self._enabled_once = False
        self._sync_times: deque[float] = deque(maxlen=4096)
        self._sync_since_read = False
        self._wait_start = -math.inf  # periodic SYNC: feedback must be newer than this
        self._controlword = c.CMD_ENABLE_OPERATION
        #: Warning EMCYs (newest last): "unit 1 cable 2 (node 12): EMCY 0x4210 …".
        self.warnings: deque[str] = deque(maxlen=100)

    @property
    def _periodic(self) -> bool:
        return self.config.sync_period_s is not None

    # -- open / close ----------------------------------------------------------------
    def _open(self) -> None:
        cfg = self.config
        net = self._canopen.Network()
        net.NOTIFIER_CYCLE = 0.05
        kwargs: dict[str, Any] = {"interface": cfg.interface, "channel": cfg.channel}
        if cfg.interface != "virtual":
            kwargs["bitrate"] = cfg.bitrate
        try:
            net.connect(**kwargs)
        except Exception as exc:  # python-can raises many types for a missing interface
            raise RobotBackendError(
                f"interface: cannot open CAN {cfg.interface!r} channel {cfg.channel!r}: {exc}"
            ) from None
        self._network = net
        try:
            if cfg.host_heartbeat_ms:
                self._host_heartbeat = net.send_periodic(
                    0x700 + cfg.host_node_id, [_NMT_OPERATIONAL], cfg.host_heartbeat_ms / 1000
                )
            self._setup_nodes()
        except BaseException as exc:
            self._close()
            if isinstance(exc, Exception) and not isinstance(exc, RobotBackendError):
                raise RobotBackendError(f"open: {type(exc).__name__}: {exc}") from exc
            raise

    def _setup_nodes(self) -> None:
        cfg = self.config
        net = self._network
        pol = cfg.polarity or tuple((1, 1, 1) for _ in cfg.node_ids)
        for i, row in enumerate(cfg.node_ids):
            for j, node_id in enumerate(row):
                # The host addresses objects by index (sdo_errors); an EDS only tells
                # which PDOs exist.
                od = cfg.eds if cfg.eds is not None else self._canopen.ObjectDictionary()
                node = self._canopen.RemoteNode(node_id, od)
                node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_s
                node.sdo.MAX_RETRIES = 1  # one attempt (0 would retry forever)
                net.add_node(node)
                label = f"unit {i + 1} cable {j + 1} (node {node_id})"
                sdo = DriveSdo(node.sdo, label, self._canopen)
                self._drives.append(Drive(node, sdo, node_id, i, j, int(pol[i][j])))
        for d in self._drives:
            d.node.nmt.state = "PRE-OPERATIONAL"
        for d in self._drives:
            self._procedures.setup(d)
            d.node.nmt.add_heartbeat_callback(self._heartbeat_callback(d))
            d.node.emcy.add_callback(self._emcy_callback(d))
            net.subscribe(d.cob_tpdo, self._tpdo_callback(d))

    def _close(self) -> None:
        net = self._network
        if net is None:
            return
        cfg = self.config
        command = HOST_LOSS_ACTIONS[cfg.host_loss_action][1]
        try:
            for d in self._drives:  # best effort: a lost drive is already where it goes
                try:
                    d.sdo.write(c.CONTROLWORD, command, step="close")
                    if cfg.host_heartbeat_ms:
                        d.sdo.write(c.CONSUMER_HEARTBEAT, 0, 1, step="close")
                except RobotBackendError:
                    continue
            for d in self._drives:
                d.node.nmt.state = "PRE-OPERATIONAL"
        finally:
            self._network = None
            try:
                net.sync.stop()
                if self._host_heartbeat is not None:
                    self._host_heartbeat.stop()
            finally:
                self._host_heartbeat = None
                self._sync_running = False
                net.disconnect()
                self._drives = []

    # -- callbacks (CAN receive thread: no SDO here) ---------------------------------
    def _tpdo_callback(self, d: Drive) -> Callable[[int, bytes, float], None]:
        def on_tpdo(can_id: int, data: bytes, timestamp: float) -> None:
            if len(data) < _TPDO.size:
                return  # not our mapping (a stale configuration): ignore, feedback times out
            sw, counts, raw = _TPDO.unpack_from(bytes(data))
            with self._feedback:
                d.statusword, d.counts, d.torque_raw = sw, counts, raw
                d.t_s = self._clock()
                self._feedback.notify_all()
            if sw & c.SW_FAULT:
                self._on_fault(f"{d.label}: drive fault (statusword 0x{sw:04X})")

        return on_tpdo

    def classify_emcy(self, code: int, register: int) -> str:
        """ "fault", "warning" or "reset" for an EMCY with error ``code`` and error
        ``register`` 0x1001: the configured code lists first, then code 0 is an error
        reset, then error-register bit 0 (generic error) makes a fault."""
        cfg = self.config
        if code in cfg.emcy_fault_codes:
            return "fault"
        if code in cfg.emcy_warning_codes:
            return "warning"
        if code == 0:
            return "reset"
        return "fault" if register & _EMCY_GENERIC_ERROR else "warning"

    def _emcy_callback(self, d: Drive) -> Callable[[Any], None]:
        def on_emcy(err: Any) -> None:
            kind = self.classify_emcy(int(err.code), int(err.register))
            text = (
                f"{d.label}: EMCY 0x{err.code:04X} (error register 0x{err.register:02X}) "
                f"{err.get_desc()}"
            ).rstrip()
            if kind == "fault":
                self._on_fault(text)
            elif kind == "warning":
                self.warnings.append(text)

        return on_emcy

    def _heartbeat_callback(self, d: Drive) -> Callable[[int], None]:
        def on_heartbeat(state: int) -> None:
            d.heartbeat_t_s = self._clock()

        return on_heartbeat

    def _on_fault(self, message: str) -> None:
        with self._lock:
            first = self._fault is None
            if first:
                self._fault = message
            self._held = True
        if first:
            self._send_hold_frames()

    # -- enable ----------------------------------------------------------------------
    def _enable(self) -> None:
        try:
            self._enable_all()
        except RobotBackendError:
            raise
        except Exception as exc:  # e.g. a CAN send error: still name the step
            with self._lock:
                self._held = True
            raise RobotBackendError(f"enable: {type(exc).__name__}: {exc}") from exc

    def _enable_all(self) -> None:
        cfg = self.config
        with self._lock:
            self._held = True
        for d in self._drives:
            d.node.nmt.state = "OPERATIONAL"
        now = self._clock()
        for d in self._drives:
            d.heartbeat_t_s = now  # heartbeat age counts from here
            counts, sw = self._procedures.enable(d)
            with self._lock:
                # bit 4 is low now: the set-point handshake starts from "acknowledge low"
                d.counts, d.statusword, d.pp_phase = counts, sw & ~c.SW_SET_POINT_ACK, 0
                d.csp_sent.clear()
                d.csp_sent.append((self._clock(), counts))
        if self._periodic and cfg.sync_producer and not self._sync_running:
            self._network.sync.start(cfg.sync_period_s)
            self._sync_running = True
        with self._lock:
            self._fault = None
            self._controlword = c.CMD_ENABLE_OPERATION
            self._held = False
        self._sync()
        if not self.wait_feedback(cfg.feedback_timeout_s):
            missing = [d.label for d in self._drives if d.t_s < self._feedback_since()]
            self._on_fault(f"no TPDO after enable from {', '.join(missing)}")
            raise RobotBackendError(f"enable: no feedback (TPDO) from {', '.join(missing)}")
        self._enabled_once = True

    # -- command / hold --------------------------------------------------------------
    def _counts(self, motor_rad: FloatArray) -> list[int]:
        out = []
        k = self.config.counts_per_rad
        for d in self._drives:
            v = motor_rad[d.unit, d.cable] * k * d.sign
            if not _I32[0] <= v <= _I32[1]:
                raise ValueError(
                    f"motor_rad: unit {d.unit + 1} cable {d.cable + 1} = "
                    f"{motor_rad[d.unit, d.cable]:.6g} rad exceeds the drive's position range"
                )
            out.append(round(v))
        return out

    def _command(self, motor_rad: FloatArray) -> None:
        counts = self._counts(motor_rad)  # validate before anything goes out
        with self._lock:
            if not self._held:
                self._send_targets(self._controlword, counts)
        self._sync()

    def _send_targets(self, cw: int, counts: list[int]) -> None:
        send = self._network.send_message
        if self.config.mode == "pp":
            for d, n in zip(self._drives, counts, strict=True):
                ack = bool(d.statusword & c.SW_SET_POINT_ACK)
                if d.pp_phase == 1 and ack:
                    d.pp_phase = 2  # latched: release bit 4
                elif d.pp_phase == 2 and not ack:
                    d.pp_phase = 0  # released: the next rising edge may go
                if d.pp_phase == 0:
                    d.pp_phase = 1
                word = cw | c.CW_CHANGE_IMMEDIATELY
                if d.pp_phase == 1:
                    word |= c.CW_NEW_SET_POINT
                send(d.cob_rpdo, _RPDO.pack(word, n))
            return
        now = self._clock()
        window = _SYNC_SUPERVISION_PERIODS * (self.config.sync_period_s or 0.0)
        step = self.config.csp_max_step_counts
        for d, n in zip(self._drives, counts, strict=True):
            # Any target sent in the last `window` (and the newest before it) may be the
            # one the drive holds at the next SYNC: stay within one step of all of them.
            sent = d.csp_sent
            while len(sent) > 1 and sent[1][0] < now - window:
                sent.popleft()
            lo = max(v for _, v in sent) - step
            hi = min(v for _, v in sent) + step
            target = min(max(n, lo), hi)
            sent.append((now, target))
            send(d.cob_rpdo, _RPDO.pack(cw, target))

    def _send_hold_frames(self) -> None:
        net = self._network
        if net is None:
            return
        with self._lock:
            targets = [(d, d.counts, c.decode_state(d.statusword)) for d in self._drives]
            for d, counts, _ in targets:
                d.csp_sent.clear()
                d.csp_sent.append((self._clock(), counts))
        if self.config.hold_action == "quick_stop":
            cw = c.CMD_QUICK_STOP
        else:
            cw = c.CMD_ENABLE_OPERATION | c.CW_HALT  # bit 4 low: no set-point is latched
        for d, counts, state in targets:
            if state is not State.OPERATION_ENABLED:
                continue  # a faulted or disabled drive takes no set-point
            try:
                net.send_message(d.cob_rpdo, _RPDO.pack(cw, counts))
            except Exception:
                continue

    def _hold(self, reason: str | None) -> None:
        with self._lock:
            if reason is not None and self._fault is None:
                self._fault = reason
            self._held = True
        if self._network is not None:
            self._send_hold_frames()
            self._sync()

    # -- SYNC / read -----------------------------------------------------------------
    def _sync(self) -> None:
        if self._network is None or self._periodic:
            return
        with self._lock:
            self._sync_times.append(self._clock())
            self._sync_since_read = True
        self._network.sync.transmit()

    def _feedback_since(self) -> float:
        if self._periodic:
            return self._wait_start
        return self._sync_times[-1] if self._sync_times else -math.inf

    def wait_feedback(self, timeout_s: float) -> bool:
        """Block until every drive has answered the last SYNC (one SYNC per command) or
        sent a TPDO since this call (periodic SYNC); False on timeout."""
        deadline = self._clock() + timeout_s
        with self._feedback:
            self._wait_start = self._clock()
            while True:
                since = self._feedback_since()
                if all(d.t_s >= since for d in self._drives):
                    return True
                remaining = deadline - self._clock()
                if remaining <= 0:
                    return False
                self._feedback.wait(remaining)

    def read(self) -> MotorState:
        self._require_open()
        if not self._sync_since_read:
            self._sync()  # nobody commanded since the last read: still sample
        self._check_timeouts()
        n = self.n_units
        pos = np.zeros((n, 3))
        tau = np.zeros((n, 3))
        k = self.config.counts_per_rad
        with self._lock:
            self._sync_since_read = False
            for d in self._drives:
                pos[d.unit, d.cable] = d.counts * d.sign / k
                tau[d.unit, d.cable] = d.torque_raw * d.sign * d.torque_scale
            t = min(d.t_s for d in self._drives)
            return MotorState(
                t_s=t if math.isfinite(t) else self._clock(),
                position_rad=pos,
                torque_Nm=tau,
                fault=self._fault,
                held=self._held,
            )

    def _check_timeouts(self) -> None:
        cfg = self.config
        if not self._enabled_once or self._fault is not None:
            return
        now = self._clock()
        for d in self._drives:
            if cfg.heartbeat_ms and now - d.heartbeat_t_s > cfg.heartbeat_timeout_s:
                self._on_fault(f"{d.label}: heartbeat lost for {now - d.heartbeat_t_s:.3f} s")
                return
            if self._periodic:
                if now - d.t_s > cfg.feedback_timeout_s:
                    self._on_fault(
                        f"{d.label}: no TPDO for {now - d.t_s:.3f} s with SYNC every "
                        f"{cfg.sync_period_s} s (feedback lost)"
                    )
                    return
                continue
            with self._lock:
                times = list(self._sync_times)
            k = bisect.bisect_right(times, d.t_s)
            if k < len(times) and now - times[k] > cfg.feedback_timeout_s:
                self._on_fault(
                    f"{d.label}: no TPDO for {now - times[k]:.3f} s after SYNC (feedback lost)"
                )
                return


__all__ = ["CanopenConfig", "CanopenRobot"]
