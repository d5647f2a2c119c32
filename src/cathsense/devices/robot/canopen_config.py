"""Settings of the ``canopen`` robot backend (:class:`CanopenConfig`), from code, a mapping
or the ``[canopen]`` table of a TOML file."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.devices.robot import cia402 as c

#: host_loss_action -> abort connection option code 0x6007, and the controlword close()
#: sends so that an orderly close ends where a lost host would.
HOST_LOSS_ACTIONS: dict[str, tuple[int, int]] = {
    "disable_voltage": (c.ABORT_DISABLE_VOLTAGE, c.CMD_DISABLE_VOLTAGE),
    "quick_stop": (c.ABORT_QUICK_STOP, c.CMD_QUICK_STOP),
}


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
    sync_period_s: None sends one SYNC after every command (pp only); else the SYNC
        period of python-can's periodic producer (required for csp; written to 0x60C2
        and, when ``sync_producer``, to 0x1006).
    sync_producer: the backend sends SYNC (False: another device on the bus does, at
        ``sync_period_s``).
    csp_max_speed_rad_s: csp only: the target moves at most this far per SYNC period
        (motor angle per s); a farther set-point is approached over several cycles.
    heartbeat_ms: producer heartbeat written to every drive (0 = off, no check).
    host_node_id: the node ID of the host's own heartbeat (0x700 + ID).
    host_heartbeat_ms: period of the host's heartbeat (0 = none, no 0x1016 either).
    host_heartbeat_timeout_ms: the drives' consumer heartbeat time 0x1016 for the host.
    host_loss_action: what the drives do when the host's heartbeat stops (0x6007), and
        where close() leaves them: "disable_voltage" (power stage off, switch on
        disabled) or "quick_stop" (quick stop, then as 0x605A says).
    emcy_warning_codes / emcy_fault_codes: EMCY error codes (e.g. vendor-specific
        0xFF00…) to treat as warnings / faults whatever the error register says.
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
    sync_producer: bool = True
    csp_max_speed_rad_s: float = 20.0
    heartbeat_ms: int = 50
    heartbeat_timeout_s: float = 0.25
    feedback_timeout_s: float = 0.1
    sdo_timeout_s: float = 0.3
    state_timeout_s: float = 0.5
    hold_action: str = "halt"
    host_node_id: int = 127
    host_heartbeat_ms: int = 20
    host_heartbeat_timeout_ms: int = 100
    host_loss_action: str = "disable_voltage"
    emcy_warning_codes: tuple[int, ...] = ()
    emcy_fault_codes: tuple[int, ...] = ()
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
        if self.sync_period_s is not None:
            if not self.sync_period_s > 0:
                raise ValueError(f"sync_period_s: must be > 0 or absent, got {self.sync_period_s}")
            c.interpolation_period(self.sync_period_s)  # representable in 0x60C2
            if abs(self.sync_period_s * 1e6 - round(self.sync_period_s * 1e6)) > 1e-6:
                raise ValueError(f"sync_period_s: {self.sync_period_s} s is not whole µs (0x1006)")
        elif self.mode == "csp":
            raise ValueError(
                "sync_period_s: csp needs a steady SYNC period (the drive's interpolation "
                "period), e.g. sync_period_s = 0.002"
            )
        elif not self.sync_producer:
            raise ValueError("sync_period_s: needed when another device produces SYNC")
        if not (math.isfinite(self.csp_max_speed_rad_s) and self.csp_max_speed_rad_s > 0):
            raise ValueError(
                f"csp_max_speed_rad_s: must be a positive number, got {self.csp_max_speed_rad_s}"
            )
        for name in ("heartbeat_ms", "host_heartbeat_ms", "host_heartbeat_timeout_ms"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 0 <= v <= 65535):
                raise ValueError(f"{name}: must be an integer 0…65535, got {v!r}")
        if not 1 <= self.host_node_id <= 127 or self.host_node_id in flat:
            raise ValueError(
                f"host_node_id: must be 1…127 and not a drive's node ID, got {self.host_node_id}"
            )
        if self.host_heartbeat_ms and self.host_heartbeat_timeout_ms < 2 * self.host_heartbeat_ms:
            raise ValueError(
                f"host_heartbeat_timeout_ms: must be ≥ 2 × host_heartbeat_ms "
                f"({self.host_heartbeat_ms}), got {self.host_heartbeat_timeout_ms}"
            )
        if self.host_loss_action not in HOST_LOSS_ACTIONS:
            raise ValueError(
                f"host_loss_action: expected one of {', '.join(HOST_LOSS_ACTIONS)}, "
                f"got {self.host_loss_action!r}"
            )
        for name in ("emcy_warning_codes", "emcy_fault_codes"):
            codes = getattr(self, name)
            if any(not (isinstance(v, int) and 0 < v <= 0xFFFF) for v in codes):
                raise ValueError(f"{name}: EMCY codes must be integers 0x0001…0xFFFF, got {codes}")
        both = set(self.emcy_warning_codes) & set(self.emcy_fault_codes)
        if both:
            raise ValueError(
                f"emcy_warning_codes: {', '.join(f'0x{v:04X}' for v in sorted(both))} "
                "also listed in emcy_fault_codes"
            )

    @property
    def n_units(self) -> int:
        return len(self.node_ids)

    @property
    def counts_per_rad(self) -> float:
        return self.counts_per_rev * self.encoder_ratio / (2.0 * math.pi)

    @property
    def csp_max_step_counts(self) -> int:
        """The largest csp target step per SYNC period, in counts (≥ 1)."""
        period = self.sync_period_s or 0.0
        return max(1, math.floor(self.csp_max_speed_rad_s * period * self.counts_per_rad))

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
            for name in ("emcy_warning_codes", "emcy_fault_codes"):
                if name in data:
                    kwargs[name] = tuple(int(v) for v in data[name])
        except (TypeError, ValueError):
            raise ValueError(
                f"{source}: node_ids/polarity/emcy_*_codes must be lists of integers"
            ) from None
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


__all__ = ["HOST_LOSS_ACTIONS", "CanopenConfig"]
