"""The synchronous MCAP writer: one file, the caller's thread (see :mod:`.sinks` for the
thread and process around it).

``write(topic, t_s, payload)`` routes a message by its topic (:mod:`.mcap_schema`): a block
topic is gathered into a :class:`~cathsense.io.blocks.BlockBuffer` and written as one
protobuf message every ``block_len`` samples (and on every flush, so a flush loses
nothing); any other topic is written as compact JSON. With a robot, the derived Foxglove
channels follow (:class:`~cathsense.io.foxglove_view.FoxgloveDeriver`). ``flush()`` closes
the chunk and flushes the file (everything up to it survives a crash); ``close()`` writes
the summary section.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import platform
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.io.blocks import BlockBuffer
from cathsense.io.mcap_schema import (
    BLOCKS,
    CHANNELS,
    FOXGLOVE,
    block_descriptor_set,
    foxglove_schema,
    open_schema,
    to_jsonable,
)
from cathsense.robot import Robot, robot_to_dict


class RecordingError(CathsenseError, RuntimeError):
    """A recording could not be written or read; the message names the file."""


def import_mcap() -> Any:
    try:
        import mcap.writer
    except ImportError:
        raise ImportError(
            "recording needs the mcap package: pip install cathsense[record]"
        ) from None
    return mcap


def versions() -> dict[str, str]:
    """The ``cathsense`` metadata record: versions, host, start time."""
    from importlib.metadata import PackageNotFoundError, version

    out = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "wall_time_at_start_s": f"{time.time():.6f}",
        "monotonic_at_start_s": f"{time.monotonic():.6f}",
    }
    for pkg in ("cathsense", "numpy", "scipy", "mcap", "foxglove-sdk", "canopen", "python-can"):
        with contextlib.suppress(PackageNotFoundError):
            out[pkg] = version(pkg)
    return out


def _fast_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(type(obj).__name__)


COMPRESSION = ("zstd", "lz4", "none")
COUNTS_KEY = "cathsense.samples"


class McapWriter:
    """Writes a cathsense MCAP log synchronously (not thread-safe: wrap it in a sink).

    path: output file (overwritten); robot, scene, settings: stored in the file
    (``robot.json``, ``scene.json``, metadata ``settings``); foxglove: derive the Foxglove
    channels (needs ``robot``); rates_Hz: their rates (:data:`RUNTIME_RATES_Hz`);
    block_len: samples per block message; fsync: also fsync on every flush.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        robot: Robot | None = None,
        scene: Mapping[str, Any] | None = None,
        settings: Mapping[str, Any] | None = None,
        compression: str = "zstd",
        fsync: bool = False,
        foxglove: bool = True,
        rates_Hz: Mapping[str, float] | None = None,
        block_len: int = 1000,
    ) -> None:
        import_mcap()
        from mcap.writer import CompressionType, Writer

        if compression not in COMPRESSION:
            raise ValueError(
                f"compression: expected one of {', '.join(COMPRESSION)}, got {compression!r}"
            )
        if not (isinstance(block_len, int) and block_len >= 1):
            raise ValueError(f"block_len: must be an integer >= 1, got {block_len!r}")
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot write: {exc}") from None
        comp = getattr(CompressionType, compression.upper())
        self._writer = Writer(self._file, chunk_size=512 * 1024, compression=comp)
        self._writer.start(profile="", library="cathsense")
        self._fsync = fsync
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._blocks: dict[str, BlockBuffer] = {}
        self.block_len = block_len
        self.messages_written = 0
        self.samples: dict[str, int] = {}
        self.closed = False
        self._deriver: Any = None
        if foxglove and robot is not None:
            from cathsense.io.foxglove_view import FoxgloveDeriver

            self._deriver = FoxgloveDeriver(robot, scene, rates_Hz)
        for topic in (*CHANNELS, *BLOCKS):
            self._channel(topic)
        if self._deriver is not None:
            for topic in FOXGLOVE:
                self._channel(topic)
        now_ns = time.time_ns()
        self._writer.add_metadata("cathsense", versions())
        if settings:
            self._writer.add_metadata(
                "settings", {str(k): json.dumps(to_jsonable(v)) for k, v in settings.items()}
            )
        if robot is not None:
            self.attach("robot.json", json.dumps(robot_to_dict(robot), indent=1).encode(), now_ns)
        if scene is not None:
            self.attach("scene.json", json.dumps(to_jsonable(scene), indent=1).encode(), now_ns)
        self._writer.flush()  # the header, schemas and metadata survive any crash
        self._file.flush()

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schema_ids.get(name)
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding=encoding, data=data)
            self._schema_ids[name] = sid
        return sid

    def _channel(self, topic: str) -> int:
        cid = self._channel_ids.get(topic)
        if cid is not None:
            return cid
        if topic in BLOCKS:
            sid = self._schema(BLOCKS[topic].name, "protobuf", block_descriptor_set())
            enc = "protobuf"
        elif topic in FOXGLOVE:
            sid = self._schema(*foxglove_schema(FOXGLOVE[topic]))
            enc = "protobuf"
        else:
            name, schema = CHANNELS.get(topic) or open_schema(topic)
            sid = self._schema(name, "jsonschema", json.dumps(schema).encode())
            enc = "json"
        cid = self._writer.register_channel(topic=topic, message_encoding=enc, schema_id=sid)
        self._channel_ids[topic] = cid
        return cid

    def attach(
        self,
        name: str,
        data: bytes,
        time_ns: int | None = None,
        media_type: str = "application/json",
    ) -> None:
        """Store a file in the log."""
        t = time.time_ns() if time_ns is None else time_ns
        self._writer.add_attachment(
            create_time=t, log_time=t, name=name, media_type=media_type, data=data
        )

    def _raw(self, topic: str, t_s: float, data: bytes) -> None:
        t_ns = max(0, round(t_s * 1e9))
        self._writer.add_message(
            channel_id=self._channel(topic), log_time=t_ns, data=data, publish_time=t_ns
        )

    def write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        """Record one message (``payload`` without ``t_s``; arrays or nested lists)."""
        if self.closed:
            raise RecordingError(f"{self.path}: writer is closed")
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: must be finite, got {t_s!r}")
        spec = BLOCKS.get(topic)
        if spec is not None:
            buf = self._blocks.get(topic)
            if buf is None:
                buf = self._blocks[topic] = BlockBuffer(spec)
            buf.add(t_s, payload)
            self.samples[topic] = self.samples.get(topic, 0) + 1
            if len(buf) >= self.block_len:
                self._emit_block(topic, buf)
        else:
            body = {"t_s": t_s, **payload}
            try:  # fast path: arrays through ``default``, refuses NaN
                text = json.dumps(
                    body, separators=(",", ":"), allow_nan=False, default=_fast_default
                )
            except (ValueError, TypeError):  # NaN/inf or exotic types: the careful path
                text = json.dumps(to_jsonable(body), separators=(",", ":"))
            self._raw(topic, t_s, text.encode())
            self.samples[topic] = self.samples.get(topic, 0) + 1
        self.messages_written += 1
        if self._deriver is not None:
            for dtopic, dt_s, msg in self._deriver.feed(topic, t_s, payload):
                if isinstance(msg, dict):
                    body = {"t_s": dt_s, **msg}
                    self._raw(dtopic, dt_s, json.dumps(body, separators=(",", ":")).encode())
                else:
                    self._raw(dtopic, dt_s, msg.encode())
                self.samples[dtopic] = self.samples.get(dtopic, 0) + 1

    def _emit_block(self, topic: str, buf: BlockBuffer) -> None:
        t0 = buf.first_t_s
        if t0 is not None:
            self._raw(topic, t0, buf.take())

    def flush(self) -> None:
        """Write the gathered blocks, close the chunk and flush the file."""
        for topic, buf in self._blocks.items():
            if len(buf):
                self._emit_block(topic, buf)
        self._writer.flush()
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        """Write the gathered blocks and the summary section; close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            for topic, buf in self._blocks.items():
                if len(buf):
                    self._emit_block(topic, buf)
            # samples per channel (a block counts its samples): a complete file's reader
            # needs not decompress the chunks to count them
            self._writer.add_metadata(
                COUNTS_KEY, {k: str(v) for k, v in sorted(self.samples.items())}
            )
            self._writer.finish()
        finally:
            self._file.close()


__all__ = ["COMPRESSION", "COUNTS_KEY", "McapWriter", "RecordingError", "import_mcap", "versions"]
