"""The ``canopen`` robot backend: one CiA 402 position drive (e.g. Maxon EPOS) per cable.

Needs ``pip install cathsense[canopen]`` (python-can + python-canopen), imported when
the backend is constructed.

What it does on the bus (node IDs per cable from :class:`CanopenConfig`):

- ``open()``: connect, NMT pre-operational, check every node answers SDO (device type
  0x1000), read rated torque 0x6076 / rated current 0x6075 unless configured, write
  modes of operation 0x6060 (1 = profile position, 8 = cyclic synchronous position),
  the producer heartbeat 0x1017, and the PDO mapping (see
  :mod:`~cathsense.devices.robot.cia402`): RPDO1 = controlword + target position
  (asynchronous), TPDO1 = statusword + position actual 0x6064 + torque actual 0x6077
  (or current actual 0x6078), sent on SYNC.
- ``enable()``: NMT start; per drive: fault reset if faulted, target := position actual
  (no jump), then shutdown → switch on → enable operation through controlword 0x6040,
  each step confirmed on statusword 0x6041 within ``state_timeout_s``; then one SYNC
  and all TPDOs must arrive within ``feedback_timeout_s``.
- ``command(θ)``: counts = θ·counts_per_rad·polarity; profile position sends the target
  with the new-set-point bit low, then high with change-set-immediately (one rising
  edge per command); cyclic synchronous position sends one frame. Then one SYNC, unless
  ``sync_period_s`` runs a periodic SYNC producer instead.
- ``read()``: the latest TPDO of every drive (non-blocking; ``wait_feedback`` blocks for
  the answer to the last SYNC). Torque: 0x6077 ‰ × rated torque, or 0x6078 ‰ × rated
  current × K_t.
- Fault reaction: a statusword fault bit, an EMCY, a heartbeat older than
  ``heartbeat_timeout_s`` or a SYNC left unanswered for ``feedback_timeout_s`` holds the
  robot — every drive still enabled gets halt (bit 8, default) or quick stop with its
  actual position as target, through PDOs only (safe from the CAN receive thread) —
  and the first fault is reported in ``read().fault`` until ``enable()`` succeeds.

Bus budget: a pp command is 2 frames per drive per tick plus one TPDO; at 1 Mbit/s nine
drives fit at ~300 Hz (csp: ~500 Hz). Run the set-points slower than the estimator, or
spread the drives over several buses, for higher rates.

A config file section (TOML)::

    [canopen]
    interface = "socketcan"
    channel = "can0"
    bitrate = 1000000
    node_ids = [[1, 2, 3], [4, 5, 6], [7, 8, 9]]   # per unit, cables 1..3
    mode = "pp"                                     # or "csp"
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
import tomllib
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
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
from cathsense.devices.robot.cia402 import State
from cathsense.robot import Robot

_RPDO = struct.Struct("<Hi")  # controlword, target position
_TPDO = struct.Struct("<Hih")  # statusword, position actual, torque/current actual
_I32 = (-(2**31), 2**31 - 1)


@dataclass(frozen=True)
class CanopenConfig:
    """Settings of the canopen backend (SI units unless the name says otherwise).

    node_ids: (N, 3) node IDs, unit 1…N from the base, cables 1…3.
    polarity: (N, 3) of ±1 (drive counts per positive motor angle), or None for all +1.
    counts_per_rev: encoder counts (after quadrature) per encoder-shaft turn.
    encoder_ratio: encoder-shaft turns per turn of the motor angle θ (1 when the encoder
        sits on the motor shaft, 1/G when it reads the drum).
    rated_torque_Nm / rated_current_A: None reads 0x6076 / 0x6075 from each drive.
    torque_constant_Nm_per_A: for torque_source="current"; None takes the robot's.
    sync_period_s: None sends one SYNC after every command; else a periodic producer.
    heartbeat_ms: producer heartbeat written to every drive (0 = off, no check).
    """

    node_ids: tuple[tuple[int, int, int], ...]
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    mode: str = "pp"
    counts_per_rev: float = 4096.0
    encoder_ratio: float = 1.0
    polarity: tuple[tuple[int, int, int], ...] | None = None
    torque_source: str = "torque"
    rated_torque_Nm: float | None = None
    rated_current_A: float | None = None
    torque_constant_Nm_per_A: float | None = None
    sync_period_s: float | None = None
    heartbeat_ms: int = 50
    heartbeat_timeout_s: float = 0.25
    feedback_timeout_s: float = 0.1
    sdo_timeout_s: float = 0.3
    state_timeout_s: float = 0.5
    hold_action: str = "halt"
    eds: str | None = None

    def __post_init__(self) -> None:
        ids = np.asarray(self.node_ids)
        if ids.ndim != 2 or ids.shape[1] != 3 or ids.shape[0] < 1:
            raise ValueError(f"node_ids: expected a list of [id1, id2, id3] per unit, got {ids}")
        flat = [int(v) for v in ids.ravel()]
        if any(not 1 <= v <= 127 for v in flat):
            raise ValueError(f"node_ids: every node ID must be 1…127, got {flat}")
        if len(set(flat)) != len(flat):
            raise ValueError(f"node_ids: duplicate node IDs in {flat}")
        if self.polarity is not None:
            pol = np.asarray(self.polarity)
            if pol.shape != ids.shape or not np.all(np.isin(pol, (-1, 1))):
                raise ValueError(f"polarity: expected ±1 of shape {ids.shape}, got {pol}")
        if self.mode not in ("pp", "csp"):
            raise ValueError(f"mode: expected 'pp' or 'csp', got {self.mode!r}")
        if self.torque_source not in ("torque", "current"):
            raise ValueError(
                f"torque_source: expected 'torque' or 'current', got {self.torque_source!r}"
            )
        if self.hold_action not in ("halt", "quick_stop"):
            raise ValueError(
                f"hold_action: expected 'halt' or 'quick_stop', got {self.hold_action!r}"
            )
        for name in (
            "counts_per_rev",
            "encoder_ratio",
            "heartbeat_timeout_s",
            "feedback_timeout_s",
            "sdo_timeout_s",
            "state_timeout_s",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        for name in ("rated_torque_Nm", "rated_current_A", "torque_constant_Nm_per_A"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number or absent, got {v!r}")
        if self.sync_period_s is not None and not self.sync_period_s > 0:
            raise ValueError(f"sync_period_s: must be > 0 or absent, got {self.sync_period_s}")
        if not 0 <= self.heartbeat_ms <= 65535:
            raise ValueError(f"heartbeat_ms: must be 0…65535, got {self.heartbeat_ms}")

    @property
    def n_units(self) -> int:
        return len(self.node_ids)

    @property
    def counts_per_rad(self) -> float:
        return self.counts_per_rev * self.encoder_ratio / (2.0 * math.pi)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<config>") -> CanopenConfig:
        """Build from a dict (e.g. a TOML table); errors name ``source`` and the key."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown canopen key(s) {', '.join(unknown)}")
        if "node_ids" not in data:
            raise ValueError(f"{source}: canopen.node_ids is required")
        kwargs = dict(data)
        try:
            kwargs["node_ids"] = tuple(tuple(int(v) for v in row) for row in data["node_ids"])
            if data.get("polarity") is not None:
                kwargs["polarity"] = tuple(tuple(int(v) for v in row) for row in data["polarity"])
        except (TypeError, ValueError):
            raise ValueError(f"{source}: node_ids/polarity must be lists of integers") from None
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: canopen.{exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path, section: str = "canopen") -> CanopenConfig:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{p}: {exc}") from None
        if section not in data:
            raise ValueError(f"{p}: no [{section}] section")
        return cls.from_mapping(data[section], source=str(p))


@dataclass
class _Drive:
    node: Any
    node_id: int
    unit: int  # 0-based
    cable: int  # 0-based
    sign: int
    cob_rpdo: int = 0
    statusword: int = 0
    counts: int = 0
    torque_raw: int = 0
    t_s: float = -math.inf  # arrival time of the last TPDO
    heartbeat_t_s: float = -math.inf
    torque_scale: float = 0.0  # N·m per raw unit

    @property
    def label(self) -> str:
        return f"unit {self.unit + 1} cable {self.cable + 1} (node {self.node_id})"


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
        self._canopen = c._import_canopen()
        self.config = cfg
        self.robot = robot
        self._clock = clock
        self._lock = threading.RLock()
        self._feedback = threading.Condition(self._lock)
        self._drives: list[_Drive] = []
        self._network: Any = None
        self._held = True
        self._fault: str | None = None
        self._enabled_once = False
        self._sync_times: deque[float] = deque(maxlen=4096)
        self._sync_since_read = False
        self._controlword = c.CMD_ENABLE_OPERATION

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
            self._setup_nodes()
        except BaseException:
            self._close()
            raise

    def _setup_nodes(self) -> None:
        cfg = self.config
        net = self._network
        pol = cfg.polarity or tuple((1, 1, 1) for _ in cfg.node_ids)
        for i, row in enumerate(cfg.node_ids):
            for j, node_id in enumerate(row):
                od = cfg.eds if cfg.eds is not None else c.build_object_dictionary(node_id)
                node = self._canopen.RemoteNode(node_id, od)
                node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_s
                node.sdo.MAX_RETRIES = 1  # one attempt (0 would retry forever)
                net.add_node(node)
                self._drives.append(_Drive(node, node_id, i, j, int(pol[i][j])))
        for d in self._drives:
            d.node.nmt.state = "PRE-OPERATIONAL"
        for d in self._drives:
            try:
                d.node.sdo[c.DEVICE_TYPE].raw  # noqa: B018 - a read that must answer
            except Exception:
                raise RobotBackendError(f"{d.label} does not answer SDO") from None
            d.torque_scale = self._torque_scale(d)
            d.node.sdo[c.MODES_OF_OPERATION].raw = (
                c.MODE_PROFILE_POSITION if cfg.mode == "pp" else c.MODE_CYCLIC_SYNC_POSITION
            )
            self._configure_pdos(d)
            d.node.sdo[c.PRODUCER_HEARTBEAT_MS].raw = cfg.heartbeat_ms
            d.node.nmt.add_heartbeat_callback(self._heartbeat_callback(d))
            d.node.emcy.add_callback(self._emcy_callback(d))

    def _torque_scale(self, d: _Drive) -> float:
        cfg = self.config
        if cfg.torque_source == "torque":
            rated = cfg.rated_torque_Nm
            if rated is None:
                rated = d.node.sdo[c.RATED_TORQUE_MNM].raw / 1000.0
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
            amps = d.node.sdo[c.RATED_CURRENT_MA].raw / 1000.0
        return float(amps) / 1000.0 * float(kt)

    def _configure_pdos(self, d: _Drive) -> None:
        node = d.node
        rp = node.rpdo[1]
        rp.clear()
        rp.add_variable(c.CONTROLWORD)
        rp.add_variable(c.TARGET_POSITION)
        rp.cob_id = 0x200 + d.node_id
        rp.trans_type = 255
        rp.enabled = True
        rp.save()
        d.cob_rpdo = rp.cob_id
        tp = node.tpdo[1]
        tp.clear()
        tp.add_variable(c.STATUSWORD)
        tp.add_variable(c.POSITION_ACTUAL)
        tp.add_variable(
            c.TORQUE_ACTUAL if self.config.torque_source == "torque" else c.CURRENT_ACTUAL
        )
        tp.cob_id = 0x180 + d.node_id
        tp.trans_type = 1
        tp.enabled = True
        tp.save()
        tp.add_callback(self._tpdo_callback(d))

    def _close(self) -> None:
        net = self._network
        self._network = None
        if net is None:
            return
        try:
            net.sync.stop()
        finally:
            net.disconnect()
        self._drives = []

    # -- callbacks (CAN receive thread: no SDO here) ---------------------------------
    def _tpdo_callback(self, d: _Drive) -> Callable[[Any], None]:
        def on_tpdo(pdo_map: Any) -> None:
            sw, counts, raw = _TPDO.unpack_from(bytes(pdo_map.data))
            with self._feedback:
                d.statusword, d.counts, d.torque_raw = sw, counts, raw
                d.t_s = self._clock()
                self._feedback.notify_all()
            if sw & c.SW_FAULT:
                self._on_fault(f"{d.label}: drive fault (statusword 0x{sw:04X})")

        return on_tpdo

    def _emcy_callback(self, d: _Drive) -> Callable[[Any], None]:
        def on_emcy(err: Any) -> None:
            if err.code & 0xFF00:
                self._on_fault(f"{d.label}: EMCY 0x{err.code:04X} {err.get_desc()}".rstrip())

        return on_emcy

    def _heartbeat_callback(self, d: _Drive) -> Callable[[int], None]:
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
        cfg = self.config
        with self._lock:
            self._held = True
        for d in self._drives:
            d.node.nmt.state = "OPERATIONAL"
        now = self._clock()
        for d in self._drives:
            d.heartbeat_t_s = now  # heartbeat age counts from here
            self._enable_drive(d)
        if cfg.sync_period_s is not None:
            self._network.sync.start(cfg.sync_period_s)
        with self._lock:
            self._fault = None
            self._controlword = c.CMD_ENABLE_OPERATION
            self._held = False
        self._sync()
        if not self.wait_feedback(cfg.feedback_timeout_s):
            missing = [d.label for d in self._drives if d.t_s < self._sync_times[-1]]
            self._on_fault(f"no TPDO after enable from {', '.join(missing)}")
            raise RobotBackendError(f"enable: no feedback from {', '.join(missing)}")
        self._enabled_once = True

    def _enable_drive(self, d: _Drive) -> None:
        sdo = d.node.sdo
        state = c.decode_state(sdo[c.STATUSWORD].raw)
        if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            sdo[c.CONTROLWORD].raw = 0
            sdo[c.CONTROLWORD].raw = c.CMD_FAULT_RESET
            self._wait_state(d, (State.SWITCH_ON_DISABLED,), "fault reset")
            sdo[c.CONTROLWORD].raw = 0
        counts = int(sdo[c.POSITION_ACTUAL].raw)
        sdo[c.TARGET_POSITION].raw = counts
        with self._lock:
            d.counts = counts
        state = c.decode_state(sdo[c.STATUSWORD].raw)
        if state is State.QUICK_STOP_ACTIVE:
            sdo[c.CONTROLWORD].raw = c.CMD_ENABLE_OPERATION
        elif state is not State.OPERATION_ENABLED:
            sdo[c.CONTROLWORD].raw = c.CMD_SHUTDOWN
            self._wait_state(d, (State.READY_TO_SWITCH_ON,), "shutdown")
            sdo[c.CONTROLWORD].raw = c.CMD_SWITCH_ON
            self._wait_state(d, (State.SWITCHED_ON,), "switch on")
            sdo[c.CONTROLWORD].raw = c.CMD_ENABLE_OPERATION
        else:
            sdo[c.CONTROLWORD].raw = c.CMD_ENABLE_OPERATION  # clears a halt bit
        self._wait_state(d, (State.OPERATION_ENABLED,), "enable operation")

    def _wait_state(self, d: _Drive, wanted: tuple[State, ...], step: str) -> None:
        deadline = self._clock() + self.config.state_timeout_s
        while True:
            sw = int(d.node.sdo[c.STATUSWORD].raw)
            state = c.decode_state(sw)
            if state in wanted:
                return
            if self._clock() > deadline:
                raise RobotBackendError(
                    f"enable: {d.label} did not reach '{wanted[0].value}' after {step} "
                    f"(state '{state.value}', statusword 0x{sw:04X})"
                )
            time.sleep(0.001)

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
            held = self._held
            cw = self._controlword
        if not held:
            self._send_targets(cw, counts)
        self._sync()

    def _send_targets(self, cw: int, counts: list[int]) -> None:
        send = self._network.send_message
        pp = self.config.mode == "pp"
        for d, n in zip(self._drives, counts, strict=True):
            if pp:
                send(d.cob_rpdo, _RPDO.pack(cw & ~c.CW_NEW_SET_POINT, n))
                send(d.cob_rpdo, _RPDO.pack(cw | c.CW_NEW_SET_POINT | c.CW_CHANGE_IMMEDIATELY, n))
            else:
                send(d.cob_rpdo, _RPDO.pack(cw, n))

    def _send_hold_frames(self) -> None:
        net = self._network
        if net is None:
            return
        with self._lock:
            targets = [(d, d.counts, c.decode_state(d.statusword)) for d in self._drives]
        for d, counts, state in targets:
            if state is not State.OPERATION_ENABLED:
                continue  # a faulted or disabled drive takes no set-point
            try:
                if self.config.hold_action == "quick_stop":
                    net.send_message(d.cob_rpdo, _RPDO.pack(c.CMD_QUICK_STOP, counts))
                else:
                    cw = c.CMD_ENABLE_OPERATION | c.CW_HALT
                    net.send_message(d.cob_rpdo, _RPDO.pack(cw, counts))
                    if self.config.mode == "pp":
                        new = cw | c.CW_NEW_SET_POINT | c.CW_CHANGE_IMMEDIATELY
                        net.send_message(d.cob_rpdo, _RPDO.pack(new, counts))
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
        if self._network is None or self.config.sync_period_s is not None:
            return
        with self._lock:
            self._sync_times.append(self._clock())
            self._sync_since_read = True
        self._network.sync.transmit()

    def wait_feedback(self, timeout_s: float) -> bool:
        """Block until every drive has answered the last SYNC; False on timeout."""
        deadline = self._clock() + timeout_s
        with self._feedback:
            while True:
                last = self._sync_times[-1] if self._sync_times else -math.inf
                if all(d.t_s >= last for d in self._drives):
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
            with self._lock:
                times = list(self._sync_times)
            k = bisect.bisect_right(times, d.t_s)
            if k < len(times) and now - times[k] > cfg.feedback_timeout_s:
                self._on_fault(
                    f"{d.label}: no TPDO for {now - times[k]:.3f} s after SYNC (feedback lost)"
                )
                return


__all__ = ["CanopenConfig", "CanopenRobot"]
