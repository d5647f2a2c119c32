"""Recording every signal of a run to MCAP: the :class:`Recorder` the runtime and the
study write through, over a writer and a sink.

The parts: :mod:`.mcap_schema` (channels, schemas, rates), :mod:`.mcap_writer` (the
synchronous writer), :mod:`.sinks` (inline, thread, worker process), :mod:`.log_reader`
(:class:`LogReader`). Files open in Foxglove and Lichtblick as they are.

What is recorded at what rate (``docs/runtime.md``, "Recordings"): the raw 1 kHz signals
(motor state, tensions, loop timing) in full, up to 1000 samples (1 s) per protobuf block; events
(master input, set-points, master feedback) on change; glove commands on change and the
estimate at most ``rates_Hz["/estimate"]`` (the runtime: 100 Hz, :data:`RUNTIME_RATES_Hz`)
and at every change of the contacted unit, both as protobuf blocks too — the estimate is
recomputed from the raw data by ``cathsense estimate``; the Foxglove scene and transforms
at 20 Hz, the plot channels with the estimate and the glove.

    with Recorder("run.mcap", robot=robot, settings={"rate_Hz": 1000}) as rec:
        rec.motor_state(state)
        rec.write("/estimate", t_s, {"contact_unit": 2, ...})
    log = LogReader("run.mcap")
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.io.log_reader import ChannelInfo, LogReader
from cathsense.io.mcap_schema import BLOCKS, CHANNELS, RUNTIME_RATES_Hz, to_jsonable
from cathsense.io.mcap_writer import COMPRESSION, McapWriter, RecordingError, import_mcap
from cathsense.io.sinks import InlineSink, ProcessSink, ThreadSink
from cathsense.robot import Robot
from cathsense.robot.loader import robot_from_dict
from cathsense.util.closing import Closeable


def estimate_payload(est: Any, rendered_Nm: Any = None) -> dict[str, Any]:
    """A contact estimate (``cathsense.estimation.ContactEstimate``) as ``/estimate`` records it.

    rendered_Nm (3,): the torque the feedback rendered (``cathsense.render.policy``)."""
    out: dict[str, Any] = {
        "contact_unit": int(est.contact_unit),
        "valid": bool(est.valid),
        "torque_base_Nm": est.torque_base,
        "torque_local_Nm": est.torque_local,
        "dM_Nm": est.dM,
        "observable": bool(est.observable),
        "chi2": est.chi2,
        "significant": est.significant,
        "model_status": est.model_status,
        "friction_uncertain": bool(est.friction_uncertain),
    }
    if est.force_base is not None:  # the point solve's, observable or not
        out["force_base_N"] = est.force_base
        out["contact_s"] = est.contact_s
        out["contact_s_std"] = est.contact_s_std
        out["torque_origin_base_Nm"] = est.torque_origin_base
    if rendered_Nm is not None:
        out["rendered_torque_Nm"] = rendered_Nm
    return out


def _snapshot(v: Any) -> Any:
    return v.copy() if isinstance(v, np.ndarray) else v


_NUMPY = (np.ndarray, np.generic)  # a tuple: ``ndarray | generic`` is built on every call


def _listed(v: Any) -> Any:
    """Arrays as nested lists: cheaper to pickle than arrays (and a copy)."""
    return v.tolist() if isinstance(v, _NUMPY) else v


class Recorder(Closeable):
    """Writes an MCAP log (see the module docstring). Thread-safe ``write``.

    path: output file (overwritten).
    robot, scene, settings: stored in the file (robot.json, scene.json, metadata); with a
        robot the Foxglove channels are derived (``foxglove=False``: none).
    flush_period_s: close the chunk and flush the file at least this often.
    threaded: write in a background thread (the default); False: in the caller's thread.
    writer: "thread" (per ``threaded``) or "process": write in a worker process, messages
        sent in batches every ``batch_period_s``. Build it before starting threads.
    rates_Hz: maximum rates per topic (:data:`RUNTIME_RATES_Hz`); None records every
        message (the Foxglove channels then at their default 20 Hz).
    fsync: also fsync on every flush (survives power loss, costs milliseconds).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        robot: Robot | None = None,
        scene: Mapping[str, Any] | None = None,
        settings: Mapping[str, Any] | None = None,
        flush_period_s: float = 1.0,
        threaded: bool = True,
        fsync: bool = False,
        compression: str = "zstd",
        writer: str = "thread",
        batch_period_s: float = 0.01,
        rates_Hz: Mapping[str, float] | None = None,
        foxglove: bool = True,
        block_len: int = 1000,
    ) -> None:
        import_mcap()
        if compression not in COMPRESSION:
            raise ValueError(
                f"compression: expected one of {', '.join(COMPRESSION)}, got {compression!r}"
            )
        if writer not in ("thread", "process"):
            raise ValueError(f"writer: expected 'thread' or 'process', got {writer!r}")
        rates = dict(rates_Hz) if rates_Hz is not None else {"/scene": 20.0, "/tf": 20.0}
        for k, v in rates.items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"rates_Hz[{k!r}]: must be > 0, got {v!r}")
        self.path = Path(path)
        make = functools.partial(
            McapWriter,
            self.path,
            robot=robot,
            scene=to_jsonable(scene) if scene is not None else None,
            settings=settings,
            compression=compression,
            fsync=fsync,
            foxglove=foxglove,
            rates_Hz=rates,
            block_len=block_len,
        )
        name = f"recorder:{self.path.name}"
        self._process = writer == "process"
        self._sink: Any
        if self._process:
            self._sink = ProcessSink(make, self.path, flush_period_s, batch_period_s, name=name)
        elif threaded:
            self._sink = ThreadSink(make(), flush_period_s, name=name)
        else:
            self._sink = InlineSink(make(), flush_period_s)
        # decimation of JSON topics happens here, before the sink (less to send)
        raw = {tp for tp, spec in BLOCKS.items() if spec.raw}  # recorded in full
        self._period = {k: 1.0 / v for k, v in rates.items() if k not in raw}
        self._next: dict[str, float] = {}
        self._last_unit: int | None = None
        self._motor_samples = 0
        self._lock = threading.Lock()
        self._closed = False

    @property
    def flush_period_s(self) -> float:
        return float(self._sink.flush_period_s)

    @flush_period_s.setter
    def flush_period_s(self, v: float) -> None:
        self._sink.flush_period_s = v

    @property
    def messages_written(self) -> int:
        return int(self._sink.messages_written)

    @property
    def error(self) -> BaseException | None:
        return self._sink.error

    def attach(
        self,
        name: str,
        data: bytes,
        time_ns: int | None = None,
        media_type: str = "application/json",
    ) -> None:
        """Store a file in the log (e.g. the scene's source)."""
        t = time.time_ns() if time_ns is None else time_ns
        self._sink.attach(name, data, t, media_type)

    def _keep(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> bool:
        period = self._period.get(topic)
        if period is None:
            return True
        with self._lock:
            if topic == "/estimate":
                unit = int(payload.get("contact_unit") or 0)
                changed = unit != self._last_unit
                self._last_unit = unit
                if changed:
                    self._next[topic] = t_s + period
                    return True
            nxt = self._next.get(topic)
            if nxt is not None and t_s < nxt:
                return False
            self._next[topic] = t_s + period
            return True

    def write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        """Record ``payload`` (JSON-able after :func:`to_jsonable`) on ``topic`` at ``t_s``.

        Topics outside the schema's get an open JSON schema. Arrays are copied now, so the
        caller may reuse its buffers.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: recorder is closed")
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: must be finite, got {t_s!r}")
        if self._sink.error is not None:
            raise RecordingError(f"{self.path}: writer failed: {self._sink.error}")
        if topic == "/robot/motor_state":
            self._motor_samples += 1
        if not self._keep(topic, t_s, payload):
            return
        if topic == "/estimate" and "/estimate" in self._period:
            # the decimated estimate names the raw sample it was made from
            payload = {**payload, "motor_sample": self._motor_samples - 1}
        conv = _listed if self._process else _snapshot
        self._sink.write(topic, float(t_s), {k: conv(v) for k, v in payload.items()})

    def flush(self, timeout_s: float = 5.0) -> None:
        """Write everything enqueued so far, close the chunk and flush the file."""
        self._sink.flush(timeout_s)
        if self._sink.error is not None:
            raise RecordingError(f"{self.path}: writer failed: {self._sink.error}")

    def close(self) -> None:
        """Drain the queue, write the summary section and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._sink.close()

    # -- typed helpers -------------------------------------------------------------------
    def master_input(self, inp: Any) -> None:
        """A :class:`cathsense.devices.master.MasterInput` (selected_unit stored 1-based)."""
        jt = inp.joint_target
        self.write(
            "/master/input",
            inp.t_s,
            {
                "mode": inp.mode,
                "selected_unit": int(inp.selected_unit) + 1,
                "joint_target": None if jt is None else [float(jt[0]), float(jt[1])],
                "tip_target_m": inp.tip_target_m,
                "clutch": bool(inp.clutch),
                "estop": bool(inp.estop),
            },
        )

    def setpoint(self, t_s: float, motor_rad: Any, q_rad: Any = None) -> None:
        self.write("/robot/setpoint", t_s, {"motor_rad": motor_rad, "q_rad": q_rad})

    def motor_state(self, state: Any) -> None:
        """A :class:`cathsense.devices.robot.MotorState`."""
        self.write(
            "/robot/motor_state",
            state.t_s,
            {
                "position_rad": state.position_rad,
                "torque_Nm": state.torque_Nm,
                "fault": state.fault,
                "held": bool(state.held),
            },
        )

    def tensions(self, t_s: float, tensions_N: Any) -> None:
        self.write("/robot/tensions", t_s, {"tensions_N": tensions_N})

    def estimate(self, t_s: float, estimate: Mapping[str, Any] | Any) -> None:
        """An estimate as a mapping or a dataclass (its fields become the payload)."""
        payload = estimate if isinstance(estimate, Mapping) else to_jsonable(estimate)
        self.write("/estimate", t_s, dict(payload))

    def glove_command(self, t_s: float, command: Any) -> None:
        """A :class:`cathsense.render.vibrotactile.GloveCommand` (or a mapping like it)."""
        if isinstance(command, Mapping):
            payload = dict(command)
        else:
            payload = {"frequency_Hz": command.frequency_Hz, "amplitude": command.amplitude}
        self.write("/glove/command", t_s, payload)

    def master_feedback(self, t_s: float, force_N: Any, torque_Nm: Any) -> None:
        self.write("/master/feedback", t_s, {"force_N": force_N, "torque_Nm": torque_Nm})

    def loop_timing(
        self, t_s: float, tick: int, period_s: float, late: bool, compute_s: float, **extra: Any
    ) -> None:
        """One tick's timing; ``extra`` may hold ``lateness_s`` (the block's columns)."""
        self.write(
            "/loop/timing",
            t_s,
            {"tick": tick, "period_s": period_s, "late": late, "compute_s": compute_s, **extra},
        )


__all__ = [
    "BLOCKS",
    "CHANNELS",
    "ChannelInfo",
    "LogReader",
    "RUNTIME_RATES_Hz",
    "Recorder",
    "RecordingError",
    "estimate_payload",
    "robot_from_dict",
    "to_jsonable",
]
