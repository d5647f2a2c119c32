"""Reading a cathsense MCAP log, complete or cut short by a crash.

    log = LogReader("run.mcap")
    for topic, t_s, msg in log.messages(["/robot/motor_state"]):   # one dict per sample
        ...
    cols = log.columns("/robot/motor_state")   # {"t_s": (n,), "position_rad": (n, N, 3), …}

Block channels (:data:`~cathsense.io.mcap_schema.BLOCKS`) read either way: ``messages``
expands each block into per-sample dicts (as JSON channels read), ``columns`` joins the
blocks into numpy arrays without per-sample work (what ``log export`` uses). Foxglove's
protobuf channels are skipped by ``messages`` (they are for the Foxglove app).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.io.blocks import block_length, decode_block, rows
from cathsense.io.mcap_schema import BLOCKS
from cathsense.io.mcap_writer import RecordingError, import_mcap
from cathsense.robot import Robot
from cathsense.robot.loader import robot_from_dict


@dataclass(frozen=True)
class ChannelInfo:
    """One channel: ``message_count`` counts samples (a block of n samples counts n)."""

    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


class LogReader:
    """Reads a cathsense MCAP log, complete or cut short by a crash.

    ``channels``, ``metadata`` and ``attachments`` come from one scan at construction;
    ``messages()`` and ``columns()`` scan again. ``truncated`` is None for a complete
    file, else a one-line description of where the file ends early (everything before it
    is returned).
    """

    def __init__(self, path: str | Path) -> None:
        import_mcap()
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

        block_ids: set[int] = set()
        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                topics[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""), rec.message_encoding)
                if rec.topic in BLOCKS:
                    block_ids.add(rec.id)
            elif isinstance(rec, Message):
                n = block_length(rec.data) if rec.channel_id in block_ids else 1
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + n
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

    def raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log_time_ns, data) of every message on ``topics`` (all if None)."""
        from mcap.records import Channel, Message

        wanted = None if topics is None else set(topics)
        chan: dict[int, str] = {}
        for rec in self._records():
            if isinstance(rec, Channel):
                chan[rec.id] = rec.topic
            elif isinstance(rec, Message):
                topic = chan.get(rec.channel_id)
                if topic is not None and (wanted is None or topic in wanted):
                    yield topic, rec.log_time, rec.data

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, float, dict]]:
        """Yield (topic, t_s, payload) for ``topics`` (all if None), in file order; block
        channels one sample at a time; the Foxglove protobuf channels are left out."""
        for topic, t_ns, data in self.raw(topics):
            spec = BLOCKS.get(topic)
            if spec is not None:
                for t, payload in rows(spec, decode_block(spec, data)):
                    yield topic, t, payload
                continue
            info = self.channels.get(topic)
            if info is not None and info.message_encoding != "json":  # /tf, /scene
                continue
            payload = json.loads(data)
            yield topic, float(payload.get("t_s", t_ns * 1e-9)), payload

    def columns(self, topic: str) -> dict[str, Any]:
        """A block channel's samples as arrays sorted by time: ``t_s`` (n,), per-unit
        fields (n, N, 3), others (n,), sparse strings as lists (None where unset)."""
        spec = BLOCKS.get(topic)
        if spec is None:
            raise RecordingError(f"{self.path}: {topic} is not a block channel")
        parts = [decode_block(spec, data) for _, _, data in self.raw([topic])]
        out: dict[str, Any] = {}
        for f in spec.fields:
            if f.kind == "count":
                continue
            if f.kind == "sparse_str":
                out[f.name] = [v for p in parts for v in p[f.name]]
            elif parts:
                out[f.name] = np.concatenate([p[f.name] for p in parts])
            else:
                shape = (0, 0, f.per_unit) if f.per_unit else (0,)
                out[f.name] = np.zeros(shape, dtype=bool if f.kind == "bool" else float)
        order = np.argsort(out["t_s"], kind="stable")
        if parts and np.any(order != np.arange(len(order))):
            for k, v in out.items():
                out[k] = [v[i] for i in order] if isinstance(v, list) else v[order]
        return out

    def robot(self) -> Robot | None:
        """The robot stored in the log (robot.json), or None."""
        data = self.attachments.get("robot.json")
        if data is None:
            return None
        return robot_from_dict(json.loads(data), source=f"{self.path}:robot.json")

    def settings(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self.metadata.get("settings", {}).items()}


__all__ = ["ChannelInfo", "LogReader"]
