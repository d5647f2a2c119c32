"""Where a recorder's messages are written: inline, in a thread, or in a worker process.

Each sink wraps any writer with ``write(topic, t_s, payload)``, ``attach(...)``,
``flush()`` and ``close()`` (:class:`~cathsense.io.mcap_writer.McapWriter`), and offers the
same five calls plus ``error`` (the writer's first failure, re-raised on the caller's
next call) and ``messages_written``:

- :class:`InlineSink`: the caller's thread writes (tests, offline tools, the study);
- :class:`ThreadSink`: a background thread writes from a queue, and flushes every
  ``flush_period_s`` (the loop only enqueues);
- :class:`ProcessSink`: a worker process (:func:`cathsense.util.worker.start_worker`:
  niced, off CPU 0, exits with its parent) builds the writer and writes. The caller's
  messages (arrays already as lists) go in batches every ``batch_period_s``, pickled by a
  sender thread, so the 1 kHz loop never competes for the GIL with the JSON encoder, zstd
  or the Foxglove derivation. If the parent dies, the worker gets EOF or SIGTERM
  (``SystemExit``) and closes the file in a ``finally``: it ends with its summary section,
  everything sent before the death included.

After a crash of the writer's own process, everything up to the last flush is readable
(:class:`~cathsense.io.log_reader.LogReader` reports the cut).
"""

from __future__ import annotations

import contextlib
import math
import pickle
import queue
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from cathsense.io.mcap_writer import RecordingError
from cathsense.util.worker import start_worker


def _err(exc: BaseException | None) -> str | None:
    return None if exc is None else f"{type(exc).__name__}: {exc}"


def _check_period(name: str, v: float, allow_zero: bool = False) -> float:
    ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValueError(f"{name}: must be {'>= 0' if allow_zero else '> 0'}, got {v!r}")
    return float(v)


class InlineSink:
    """Writes in the caller's thread (under a lock), flushing every ``flush_period_s``."""

    def __init__(self, writer: Any, flush_period_s: float = 1.0) -> None:
        self.writer = writer
        self.flush_period_s = _check_period("flush_period_s", flush_period_s)
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self.error: BaseException | None = None

    @property
    def messages_written(self) -> int:
        return int(self.writer.messages_written)

    def write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        with self._lock:
            self.writer.write(topic, t_s, payload)
            if time.monotonic() - self._last_flush >= self.flush_period_s:
                self._flush_locked()

    def _flush_locked(self) -> None:
        self.writer.flush()
        self._last_flush = time.monotonic()

    def attach(self, name: str, data: bytes, time_ns: int, media_type: str) -> None:
        with self._lock:
            self.writer.attach(name, data, time_ns, media_type)

    def flush(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            self._flush_locked()

    def close(self) -> None:
        with self._lock:
            self.writer.close()


_STOP = object()


class ThreadSink(InlineSink):
    """Writes in a daemon thread from a queue (see the module docstring)."""

    def __init__(self, writer: Any, flush_period_s: float = 1.0, name: str = "recorder") -> None:
        super().__init__(writer, flush_period_s)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        self._queue.put(("msg", topic, t_s, payload))

    def attach(self, name: str, data: bytes, time_ns: int, media_type: str) -> None:
        self._queue.put(("attach", name, data, time_ns, media_type))

    def _run(self) -> None:
        q = self._queue
        while True:
            timeout = max(0.0, self.flush_period_s - (time.monotonic() - self._last_flush))
            try:
                item = q.get(timeout=timeout)
            except queue.Empty:
                item = ("flush", None)
            try:
                if item is _STOP:
                    return
                kind = item[0]
                with self._lock:
                    if kind == "msg":
                        self.writer.write(*item[1:])
                        if time.monotonic() - self._last_flush >= self.flush_period_s:
                            self._flush_locked()
                    elif kind == "attach":
                        self.writer.attach(*item[1:])
                    elif kind == "flush":
                        self._flush_locked()
            except BaseException as exc:  # reported on the caller's next call
                self.error = exc
            finally:
                if item is not _STOP and item[0] == "flush" and item[1] is not None:
                    item[1].set()

    def flush(self, timeout_s: float = 5.0) -> None:
        done = threading.Event()
        self._queue.put(("flush", done))
        if not done.wait(timeout_s):
            raise RecordingError(f"{self.writer.path}: flush timed out after {timeout_s} s")

    def close(self) -> None:
        self._queue.put(_STOP)
        self._thread.join()
        with self._lock:
            self.writer.close()


def _serve(conn: Any, make_writer: Callable[[], Any], flush_period_s: float) -> None:
    """The writer process: build the writer, write batches, flush on time and on request,
    and close the file however it ends (stop, EOF from a dead parent, SIGTERM)."""
    try:
        writer = make_writer()
    except BaseException as exc:
        conn.send(("failed", 0, _err(exc)))
        return
    conn.send(("ready", 0, None))
    error: BaseException | None = None
    last_flush = time.monotonic()
    try:
        while True:
            timeout = max(0.0, flush_period_s - (time.monotonic() - last_flush))
            if not conn.poll(timeout):
                writer.flush()
                last_flush = time.monotonic()
                continue
            batch = pickle.loads(conn.recv_bytes())
            if batch is None:  # the worker protocol's stop
                return
            for item in batch:
                kind = item[0]
                try:
                    if kind == "msg":
                        writer.write(*item[1:])
                    elif kind == "attach":
                        writer.attach(*item[1:])
                    elif kind == "period":
                        flush_period_s = float(item[1])
                    elif kind == "flush":
                        writer.flush()
                        last_flush = time.monotonic()
                        conn.send(("flushed", writer.messages_written, _err(error)))
                    elif kind == "stop":
                        writer.close()
                        conn.send(("closed", writer.messages_written, _err(error)))
                        return
                except Exception as exc:  # reported back on the next flush/close
                    error = error or exc
                    if kind in ("flush", "stop"):
                        conn.send(("failed", writer.messages_written, _err(exc)))
                        if kind == "stop":
                            return
            if time.monotonic() - last_flush >= flush_period_s:
                writer.flush()
                last_flush = time.monotonic()
    finally:
        with contextlib.suppress(Exception):
            writer.close()


class ProcessSink:
    """Writes in a worker process (see the module docstring).

    make_writer: builds the writer in the worker (with ``spawn`` it must pickle, e.g. a
    ``functools.partial`` of the writer class); path: for messages. Build it before
    starting threads (the worker is forked).
    """

    def __init__(
        self,
        make_writer: Callable[[], Any],
        path: Any,
        flush_period_s: float = 1.0,
        batch_period_s: float = 0.01,
        name: str = "recorder",
        ready_timeout_s: float = 60.0,
    ) -> None:
        self.path = path
        self._flush_period_s = _check_period("flush_period_s", flush_period_s)
        self.batch_period_s = _check_period("batch_period_s", batch_period_s, allow_zero=True)
        self.error: BaseException | None = None
        self.messages_written = 0
        self._pending: list[Any] = []
        self._batch_t = time.monotonic()
        self._lock = threading.Lock()
        self._worker = start_worker(_serve, (make_writer, self._flush_period_s), name=name)
        self._conn = self._worker.conn
        if not self._conn.poll(ready_timeout_s):
            self._worker.close()
            raise RecordingError(f"{path}: the writer process did not start")
        status, _, err = self._conn.recv()
        if status != "ready":
            self._worker.close()
            raise RecordingError(f"{path}: {err}")
        # a write blocks (GIL released) when the worker falls behind; the loop must not
        self._outbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._sender = threading.Thread(target=self._send, name=f"{name}-send", daemon=True)
        self._sender.start()

    @property
    def flush_period_s(self) -> float:
        return self._flush_period_s

    @flush_period_s.setter
    def flush_period_s(self, v: float) -> None:
        self._flush_period_s = _check_period("flush_period_s", v)
        self._post(("period", self._flush_period_s), now=True)

    def _send(self) -> None:
        while True:
            batch = self._outbox.get()
            try:
                self._conn.send_bytes(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))
            except (OSError, ValueError) as exc:
                self.error = exc
            if batch and batch[-1][0] == "stop":
                return

    def _post(self, item: tuple[Any, ...], now: bool = False) -> None:
        with self._lock:
            self._pending.append(item)
            t = time.monotonic()
            if now or t - self._batch_t >= self.batch_period_s:
                batch, self._pending = self._pending, []
                self._batch_t = t
                self._outbox.put(batch)

    def write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        self._post(("msg", topic, t_s, payload))
        self.messages_written += 1

    def attach(self, name: str, data: bytes, time_ns: int, media_type: str) -> None:
        self._post(("attach", name, data, time_ns, media_type), now=True)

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
        self._ask("flush", timeout_s)

    def close(self) -> None:
        try:
            self._ask("stop", 60.0)
        finally:
            self._sender.join(timeout=5.0)
            self._worker.process.join(timeout=5.0)
            self._worker.close()


__all__ = ["InlineSink", "ProcessSink", "ThreadSink"]
