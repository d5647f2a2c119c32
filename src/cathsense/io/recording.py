"""Recording every signal of a run to MCAP (JSON messages with JSON schemas).

Files open in Foxglove and Lichtblick: every channel has ``message_encoding = "json"`` and
a ``jsonschema`` schema (see :data:`CHANNELS`). Times: each message's log time is its
``t_s`` (the loop's monotonic clock) in ns; ``t_s`` is also in every payload.

Channels (unit i = 1…N from the base; arrays nested as lists, shapes as in the code):

==================  ======================  ===============================================
topic               schema                  payload
==================  ======================  ===============================================
/master/input       cathsense.MasterInput   t_s, mode, selected_unit (1-based), joint_target
                                            [α, β] rad | null, tip_target_m [x, y, z] | null,
                                            clutch, estop
/robot/setpoint     cathsense.SetPoint      t_s, motor_rad (N, 3), q_rad (N, 2) | null
/robot/motor_state  cathsense.MotorState    t_s, position_rad (N, 3), torque_Nm (N, 3),
                                            fault | null, held
/robot/tensions     cathsense.Tensions      t_s, tensions_N (N, 3)
/estimate           cathsense.Estimate      t_s, contact_unit (0 = none), torque_base_Nm (3),
                                            dM_Nm (N, 2), … (estimator fields, open schema)
/glove/command      cathsense.GloveCommand  t_s, frequency_Hz (6), amplitude (6)
/master/feedback    cathsense.MasterFeedback t_s, force_N (3), torque_Nm (3)
/loop/timing        cathsense.LoopTiming    t_s, tick, period_s, late, compute_s
==================  ======================  ===============================================

Stored with the messages: metadata ``cathsense`` (versions, host, start time), ``settings``
(JSON per key), and attachments ``robot.json`` (:func:`cathsense.robot.robot_to_dict`),
``scene.json`` and any the caller adds.

Crash safety: a background thread serialises and writes (so the real-time loop only
enqueues), and closes a chunk and flushes the file every ``flush_period_s``. With
``writer="process"`` (what the runtime uses) serialising and writing happen in a forked
worker process instead: the caller converts arrays to lists and sends a pickled batch
every ``batch_period_s``, so the 1 kHz loop never competes for the GIL with the JSON
encoder and the MCAP writer. After a crash
everything up to the last flush is readable: :class:`LogReader` reads a file without its
summary section and reports where it was cut (``LogReader.truncated``).

    with Recorder("run.mcap", robot=robot, settings={"rate_Hz": 1000}) as rec:
        rec.motor_state(state)
        rec.write("/estimate", t_s, {"contact_unit": 2, ...})
    log = LogReader("run.mcap")
    for topic, t_s, msg in log.messages(["/robot/motor_state"]):
        ...
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import queue
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.robot import Robot, parse_robot, robot_to_dict
from cathsense.util.closing import Closeable


class RecordingError(CathsenseError, RuntimeError):
    """A recording could not be written or read; the message names the file."""


def _import_mcap() -> Any:
    try:
        import mcap.writer
    except ImportError:
        raise ImportError(
            "recording needs the mcap package: pip install cathsense[record]"
        ) from None
    return mcap


def _num_array(desc: str, depth: int = 1) -> dict[str, Any]:
    item: dict[str, Any] = {"type": ["number", "null"]}
    for _ in range(depth):
        item = {"type": "array", "items": item}
    item["description"] = desc
    return item


def _schema(title: str, props: dict[str, Any], required: list[str], open_: bool = False) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": {"t_s": {"type": "number", "description": "loop clock, s"}, **props},
        "required": ["t_s", *required],
        "additionalProperties": open_,
    }


CHANNELS: dict[str, tuple[str, dict[str, Any]]] = {
    "/master/input": (
        "cathsense.MasterInput",
        _schema(
            "cathsense.MasterInput",
            {
                "mode": {"enum": ["joint", "task"]},
                "selected_unit": {"type": "integer", "minimum": 1},
                "joint_target": {
                    "type": ["array", "null"],
                    "items": {"type": "number"},
                    "description": "[alpha, beta] rad",
                },
                "tip_target_m": {"type": ["array", "null"], "items": {"type": "number"}},
                "clutch": {"type": "boolean"},
                "estop": {"type": "boolean"},
            },
            ["mode", "selected_unit", "clutch", "estop"],
        ),
    ),
    "/robot/setpoint": (
        "cathsense.SetPoint",
        _schema(
            "cathsense.SetPoint",
            {
                "motor_rad": _num_array("(N, 3) motor set-points", 2),
                "q_rad": {
                    "type": ["array", "null"],
                    "items": {"type": "array", "items": {"type": "number"}},
                    "description": "(N, 2) target joint variables (alpha, beta)",
                },
            },
            ["motor_rad"],
        ),
    ),
    "/robot/motor_state": (
        "cathsense.MotorState",
        _schema(
            "cathsense.MotorState",
            {
                "position_rad": _num_array("(N, 3) motor angles", 2),
                "torque_Nm": _num_array("(N, 3) motor torques", 2),
                "fault": {"type": ["string", "null"]},
                "held": {"type": "boolean"},
            },
            ["position_rad", "torque_Nm"],
        ),
    ),
    "/robot/tensions": (
        "cathsense.Tensions",
        _schema(
            "cathsense.Tensions",
            {"tensions_N": _num_array("(N, 3) cable tensions", 2)},
            ["tensions_N"],
        ),
    ),
    "/estimate": (
        "cathsense.Estimate",
        _schema(
            "cathsense.Estimate",
            {
                "contact_unit": {"type": "integer", "minimum": 0, "description": "0 = none"},
                "valid": {"type": "boolean"},
                "torque_base_Nm": _num_array("(3,) contact torque in frame {0}"),
                "dM_Nm": _num_array("(N, 2) change of driving moments", 2),
            },
            [],
            open_=True,
        ),
    ),
    "/glove/command": (
        "cathsense.GloveCommand",
        _schema(
            "cathsense.GloveCommand",
            {
                "frequency_Hz": _num_array("(6,) per motor"),
                "amplitude": _num_array("(6,) per motor, 0..1"),
            },
            ["frequency_Hz", "amplitude"],
            open_=True,
        ),
    ),
    "/master/feedback": (
        "cathsense.MasterFeedback",
        _schema(
            "cathsense.MasterFeedback",
            {"force_N": _num_array("(3,)"), "torque_Nm": _num_array("(3,)")},
            ["force_N", "torque_Nm"],
        ),
    ),
    "/loop/timing": (
        "cathsense.LoopTiming",
        _schema(
            "cathsense.LoopTiming",
            {
                "tick": {"type": "integer"},
                "period_s": {"type": "number"},
                "late": {"type": "boolean"},
                "compute_s": {"type": "number"},
            },
            ["period_s"],
            open_=True,
        ),
    ),
}


def to_jsonable(obj: Any) -> Any:
    """Numpy arrays/scalars, tuples and dataclasses → JSON types; non-finite → null."""
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "value"):  # enums
        return to_jsonable(obj.value)
    return str(obj)


def estimate_payload(est: Any, rendered_Nm: Any = None) -> dict[str, Any]:
    """A contact estimate (``cathsense.estimation.ContactEstimate``) as ``/estimate`` records it.

    rendered_Nm (3,): the torque the feedback rendered, where it differs in kind from the
    estimate's (the rod-model correction of the runtime's refiner)."""
    out: dict[str, Any] = {
        "contact_unit": int(est.contact_unit),
        "valid": bool(est.valid),
        "torque_base_Nm": est.torque_base,
        "torque_local_Nm": est.torque_local,
        "dM_Nm": est.dM,
        "observable": bool(est.observable),
    }
    if est.observable:
        out["force_base_N"] = est.force_base
        out["contact_s"] = est.contact_s
        out["torque_origin_base_Nm"] = est.torque_origin_base
    if rendered_Nm is not None:
        out["rendered_torque_Nm"] = rendered_Nm
    return out


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "wall_time_at_start_s": f"{time.time():.6f}",
        "monotonic_at_start_s": f"{time.monotonic():.6f}",
    }
    for pkg in ("cathsense", "numpy", "scipy", "mcap", "canopen", "python-can"):
        with contextlib.suppress(PackageNotFoundError):
            out[pkg] = version(pkg)
    return out


_STOP = object()
_FLUSH = object()


class Recorder(Closeable):
    """Writes an MCAP log (see the module docstring). Thread-safe ``write``.

    path: output file (overwritten).
    robot, scene, settings: stored in the file (robot.json, scene.json, metadata).
    flush_period_s: close the chunk and flush the file at least this often.
    threaded: serialise and write in a background thread (the default); False writes in
        the caller's thread (tests, offline tools).
    writer: "thread" (per ``threaded``) or "process": serialise and write in a forked
        worker process (niced, off CPU 0), messages sent in batches every
        ``batch_period_s`` (see the module docstring). Build it before starting threads.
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
    ) -> None:
        mcap = _import_mcap()
        from mcap.writer import CompressionType, Writer

        if not (math.isfinite(flush_period_s) and flush_period_s > 0):
            raise ValueError(f"flush_period_s: must be > 0, got {flush_period_s!r}")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        if compression not in comp:
            raise ValueError(f"compression: expected one of {', '.join(comp)}, got {compression!r}")
        if writer not in ("thread", "process"):
            raise ValueError(f"writer: expected 'thread' or 'process', got {writer!r}")
        if not (math.isfinite(batch_period_s) and batch_period_s >= 0):
            raise ValueError(f"batch_period_s: must be >= 0, got {batch_period_s!r}")
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot write: {exc}") from None
        self._mcap = mcap
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=comp[compression])
        self._writer.start(profile="", library="cathsense")
        self._channel_ids: dict[str, int] = {}
        self._conn: Any = None  # the pipe to the writer process (writer="process")
        self._fsync = fsync
        self.flush_period_s = float(flush_period_s)
        self._last_flush = time.monotonic()
        self._lock = threading.Lock()
        self._closed = False
        self.messages_written = 0
        self.error: BaseException | None = None
        for topic in CHANNELS:
            self._channel(topic)
        now_ns = time.time_ns()
        self._writer.add_metadata("cathsense", _versions())
        if settings:
            self._writer.add_metadata(
                "settings", {str(k): json.dumps(to_jsonable(v)) for k, v in settings.items()}
            )
        if robot is not None:
            self.attach("robot.json", json.dumps(robot_to_dict(robot), indent=1).encode(), now_ns)
        if scene is not None:
            self.attach("scene.json", json.dumps(to_jsonable(scene), indent=1).encode(), now_ns)
        self._writer.flush()  # the header, schemas and metadata survive any crash
        self._queue: queue.SimpleQueue[Any] | None = None
        self._thread: threading.Thread | None = None
        self._proc: Any = None
        self._pending: list[Any] = []
        self.batch_period_s = float(batch_period_s)
        self._batch_t = time.monotonic()
        if writer == "process":
            self._start_process()
        elif threaded:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(
                target=self._run, name=f"recorder:{self.path.name}", daemon=True
            )
            self._thread.start()

    # -- writing -----------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        cid = self._channel_ids.get(topic)
        if cid is None:
            name, schema = CHANNELS.get(topic, (f"cathsense.{topic.strip('/')}", None))
            if schema is None:
                schema = _schema(name, {}, [], open_=True)
            sid = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channel_ids[topic] = cid
        return cid

    def attach(
        self,
        name: str,
        data: bytes,
        time_ns: int | None = None,
        media_type: str = "application/json",
    ) -> None:
        """Store a file in the log (e.g. the scene's source)."""
        t = time.time_ns() if time_ns is None else time_ns
        if self._conn is not None:
            self._post(("attach", name, data, t, media_type), now=True)
            return
        with self._lock:
            self._writer.add_attachment(
                create_time=t, log_time=t, name=name, media_type=media_type, data=data
            )

    def write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        """Record ``payload`` (JSON-able after :func:`to_jsonable`) on ``topic`` at ``t_s``.

        Topics outside :data:`CHANNELS` get an open schema. Arrays are copied now, so the
        caller may reuse its buffers.
        """
        if self._closed:
            raise RecordingError(f"{self.path}: recorder is closed")
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: must be finite, got {t_s!r}")
        if self.error is not None:
            raise RecordingError(f"{self.path}: writer failed: {self.error}")
        if self._conn is not None:
            self._post((topic, float(t_s), {k: _listed(v) for k, v in payload.items()}))
            return
        item = (topic, float(t_s), {k: _snapshot(v) for k, v in payload.items()})
        if self._queue is not None:
            self._queue.put(item)
        else:
            self._write_now(*item)
            self._maybe_flush()

    def _write_now(self, topic: str, t_s: float, payload: dict[str, Any]) -> None:
        body = {"t_s": t_s, **payload}
        try:  # fast path: arrays through ``default``, refuses NaN
            text = json.dumps(body, separators=(",", ":"), allow_nan=False, default=_fast_default)
        except (ValueError, TypeError):  # NaN/inf or exotic types: the careful path
            text = json.dumps(to_jsonable(body), separators=(",", ":"))
        data = text.encode()
        t_ns = max(0, round(t_s * 1e9))
        with self._lock:
            cid = self._channel(topic)
            self._writer.add_message(channel_id=cid, log_time=t_ns, data=data, publish_time=t_ns)
        self.messages_written += 1

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self._flush_now()

    def _flush_now(self) -> None:
        with self._lock:
            self._writer.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()

    def _run(self) -> None:
        assert self._queue is not None
        q = self._queue
        while True:
            timeout = max(0.0, self.flush_period_s - (time.monotonic() - self._last_flush))
            try:
                item = q.get(timeout=timeout)
            except queue.Empty:
                item = _FLUSH
            try:
                if item is _STOP:
                    return
                if item is _FLUSH or isinstance(item, threading.Event):
                    self._flush_now()
                    if isinstance(item, threading.Event):
                        item.set()
                    continue
                self._write_now(*item)
                self._maybe_flush()
            except BaseException as exc:  # reported on the next write()
                self.error = exc
                if isinstance(item, threading.Event):
                    item.set()

    # -- the writer process ------------------------------------------------------------
    def _start_process(self) -> None:
        import multiprocessing as mp

        self._file.flush()  # nothing buffered in the parent's copy of the file
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(  # type: ignore[attr-defined]
            target=self._serve, args=(child,), name=f"recorder:{self.path.name}", daemon=True
        )
        self._proc.start()
        child.close()
        # the child owns the writer and the file from here on
        self._file.close()
        # Batches are pickled and written by a sender thread: a write blocks (the GIL
        # released) when the writer process falls behind, and the loop must not.
        self._outbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._sender = threading.Thread(
            target=self._send_batches, name=f"recorder-send:{self.path.name}", daemon=True
        )
        self._sender.start()

    def _send_batches(self) -> None:
        import pickle

        while True:
            batch = self._outbox.get()
            try:
                self._conn.send_bytes(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))
            except (OSError, ValueError) as exc:
                self.error = exc
            if batch and batch[-1][0] == "stop":
                return

    def _serve(self, conn: Any) -> None:
        """The writer process: write batches, flush on time and on request."""
        import pickle

        _nice_off_cpu0()
        # the parent's end, inherited: close it, so a parent that dies gives EOF here; and
        # from here on attach() and write() act directly
        self._conn.close()
        self._conn = None
        while True:
            timeout = max(0.0, self.flush_period_s - (time.monotonic() - self._last_flush))
            try:
                if not conn.poll(timeout):
                    self._flush_now()
                    continue
                batch = pickle.loads(conn.recv_bytes())
            except (EOFError, OSError):  # the parent is gone: keep what we have
                with contextlib.suppress(Exception):
                    self._writer.finish()
                    self._file.close()
                return
            for item in batch:
                try:
                    if item[0] == "msg":
                        self._write_now(*item[1:])
                    elif item[0] == "attach":
                        self.attach(*item[1:])
                    elif item[0] == "flush":
                        self._flush_now()
                        conn.send(("flushed", self.messages_written, _err(self.error)))
                    elif item[0] == "stop":
                        self._writer.finish()
                        self._file.close()
                        conn.send(("closed", self.messages_written, _err(self.error)))
                        return
                except BaseException as exc:  # reported back on the next flush/close
                    self.error = exc
                    if item[0] in ("flush", "stop"):
                        conn.send(("failed", self.messages_written, _err(exc)))
                        if item[0] == "stop":
                            return
            self._maybe_flush()

    def _post(self, item: tuple[Any, ...], now: bool = False) -> None:
        """Queue one message (or a request, ``now``) for the writer process; hand the
        batch to the sender thread when it is due."""
        if self.error is not None and not now:
            raise RecordingError(f"{self.path}: writer failed: {self.error}")
        with self._lock:
            self._pending.append(item if now else ("msg", *item))
            t = time.monotonic()
            if now or t - self._batch_t >= self.batch_period_s:
                batch, self._pending = self._pending, []
                self._batch_t = t
                self._outbox.put(batch)
        if not now:
            self.messages_written += 1

    def _ask(self, request: str, timeout_s: float) -> None:
        self._post((request,), now=True)
        if not self._conn.poll(timeout_s):
            raise RecordingError(f"{self.path}: {request} timed out after {timeout_s} s")
        _status, written, err = self._conn.recv()
        self.messages_written = int(written)
        if err is not None:
            self.error = RecordingError(err)
            raise RecordingError(f"{self.path}: writer failed: {err}")

    def flush(self, timeout_s: float = 5.0) -> None:
        """Write everything enqueued so far, close the chunk and flush the file."""
        if self._conn is not None:
            self._ask("flush", timeout_s)
            return
        if self._queue is None:
            self._flush_now()
            return
        done = threading.Event()
        self._queue.put(done)
        if not done.wait(timeout_s):
            raise RecordingError(f"{self.path}: flush timed out after {timeout_s} s")

    def close(self) -> None:
        """Drain the queue, write the summary section and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._conn is not None:
            try:
                self._ask("stop", 30.0)
            finally:
                self._sender.join(timeout=5.0)
                self._proc.join(timeout=5.0)
                self._conn.close()
            return
        if self._queue is not None and self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
        with self._lock:
            self._writer.finish()
            self._file.close()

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
        self.write(
            "/loop/timing",
            t_s,
            {"tick": tick, "period_s": period_s, "late": late, "compute_s": compute_s, **extra},
        )


def _fast_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(type(obj).__name__)


def _snapshot(v: Any) -> Any:
    return v.copy() if isinstance(v, np.ndarray) else v


def _listed(v: Any) -> Any:
    """Arrays as nested lists: cheaper to pickle than arrays (and a copy)."""
    return v.tolist() if isinstance(v, np.ndarray | np.generic) else v


def _err(exc: BaseException | None) -> str | None:
    return None if exc is None else f"{type(exc).__name__}: {exc}"


def _nice_off_cpu0() -> None:
    """Lower this process's priority and keep it off CPU 0, where the loop runs."""
    try:
        os.nice(5)
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) > 1:
            os.sched_setaffinity(0, cpus[1:])
    except (AttributeError, OSError):  # not Linux, or not allowed: run anyway
        pass


# -- reading ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


class LogReader:
    """Reads a cathsense MCAP log, complete or cut short by a crash.

    ``channels``, ``metadata`` and ``attachments`` come from one scan at construction;
    ``messages()`` scans again and yields ``(topic, t_s, payload)`` in file order.
    ``truncated`` is None for a complete file, else a one-line description of where the
    file ends early (everything before it is returned).
    """

    def __init__(self, path: str | Path) -> None:
        _import_mcap()
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: no such file")
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.truncated: str | None = None
        counts: dict[int, int] = {}
        topics: dict[int, tuple[str, str, str]] = {}
        schemas: dict[int, str] = {}
        from mcap.records import Attachment, Channel, Message, Metadata, Schema

        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                topics[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""), rec.message_encoding)
            elif isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
            elif isinstance(rec, Metadata):
                self.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                self.attachments[rec.name] = bytes(rec.data)
        self.channels: dict[str, ChannelInfo] = {
            t: ChannelInfo(t, s, e, counts.get(cid, 0)) for cid, (t, s, e) in topics.items()
        }

    def _records(self) -> Iterator[Any]:
        from mcap.exceptions import McapError
        from mcap.records import Footer
        from mcap.stream_reader import StreamReader

        n = 0
        with open(self.path, "rb") as f:
            reader = StreamReader(f, record_size_limit=1 << 30)
            try:
                for rec in reader.records:
                    n += 1
                    yield rec
                    if isinstance(rec, Footer):
                        return
            except (McapError, EOFError, ValueError, OSError, KeyError) as exc:
                if n == 0:
                    raise RecordingError(f"{self.path}: not an MCAP file ({exc})") from None
                size = self.path.stat().st_size
                self.truncated = (
                    f"{self.path}: file ends early ({size} bytes; {type(exc).__name__}: "
                    f"{exc}); read up to the last complete chunk"
                )
                return
            except Exception as exc:  # zstd/lz4 errors on a chunk cut in the middle
                self.truncated = f"{self.path}: damaged chunk at the end ({exc})"
                return
        self.truncated = f"{self.path}: file ends early (no footer); read up to the last chunk"

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, float, dict]]:
        """Yield (topic, t_s, payload) for ``topics`` (all if None), in file order."""
        from mcap.records import Channel, Message

        wanted = None if topics is None else set(topics)
        chan: dict[int, str] = {}
        for rec in self._records():
            if isinstance(rec, Channel):
                chan[rec.id] = rec.topic
            elif isinstance(rec, Message):
                topic = chan.get(rec.channel_id)
                if topic is None or (wanted is not None and topic not in wanted):
                    continue
                payload = json.loads(rec.data)
                yield topic, float(payload.get("t_s", rec.log_time * 1e-9)), payload

    def robot(self) -> Robot | None:
        """The robot stored in the log (robot.json), or None."""
        data = self.attachments.get("robot.json")
        if data is None:
            return None
        return robot_from_dict(json.loads(data), source=f"{self.path}:robot.json")

    def settings(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self.metadata.get("settings", {}).items()}


_DERIVED_KEYS = {"source", "bending_stiffness_Nm2", "torsional_stiffness_Nm2"}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def robot_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Robot:
    """Inverse of :func:`cathsense.robot.robot_to_dict` (through the validating parser)."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    arrays: list[tuple[str, list[Mapping[str, Any]]]] = []
    for k, v in data.items():
        if k in _DERIVED_KEYS or v is None:
            continue
        if isinstance(v, Mapping):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for name, rows in arrays:
        for row in rows:
            lines.append(f"[[{name}]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in row.items() if k not in _DERIVED_KEYS]
    for name, table in tables:
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if v is not None]
    return parse_robot("\n".join(lines) + "\n", source=source)


__all__ = [
    "CHANNELS",
    "ChannelInfo",
    "LogReader",
    "Recorder",
    "RecordingError",
    "robot_from_dict",
    "to_jsonable",
]
