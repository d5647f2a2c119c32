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

import contextlib
import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.io.blocks import block_length, decode_block, decode_blocks, rows
from cathsense.io.mcap_scan import (
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_FOOTER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    Rec,
    ScanError,
    collect,
    records,
)
from cathsense.io.mcap_schema import BLOCKS, BlockSpec
from cathsense.io.mcap_writer import COUNTS_KEY, RecordingError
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
    is returned). ``block_topics``: the channels stored as blocks (:data:`BLOCKS`; an older
    file's ``/estimate`` and ``/glove/command`` are JSON).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: no such file")
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.truncated: str | None = None
        if not self._scan(chunks=False):  # cut short, or an older writer: count
            self.metadata.clear()
            self.attachments.clear()
            self.truncated = None
            self._scan(chunks=True)

    def _scan(self, chunks: bool) -> bool:
        """Fill channels, metadata, attachments; without ``chunks`` only from a complete
        file's top-level records and its sample counts (False where that is not enough)."""
        counts: dict[int, int] = {}
        topics: dict[int, tuple[str, str, str]] = {}
        schemas: dict[int, str] = {}
        block_ids: set[int] = set()
        for rec in self._records(chunks):
            if rec.op == OP_MESSAGE:
                cid, _t, data = rec.fields
                counts[cid] = counts.get(cid, 0) + (block_length(data) if cid in block_ids else 1)
            elif rec.op == OP_CHANNEL:
                cid, sid, topic, enc = rec.fields
                topics[cid] = (topic, schemas.get(sid, ""), enc)
                if topic in BLOCKS and enc == "protobuf":  # (older files: JSON estimates)
                    block_ids.add(cid)
            elif rec.op == OP_SCHEMA:
                schemas[rec.fields[0]] = rec.fields[1]
            elif rec.op == OP_METADATA:
                self.metadata[rec.fields[0]] = dict(rec.fields[1])
            elif rec.op == OP_ATTACHMENT:
                self.attachments[rec.fields[0]] = rec.fields[1]
        stored = self.metadata.pop(COUNTS_KEY, None)
        if not chunks:
            if self.truncated is not None or stored is None:
                return False
            by_topic = {k: int(v) for k, v in stored.items()}
            counts = {cid: by_topic.get(t, 0) for cid, (t, _s, _e) in topics.items()}
        self.channels: dict[str, ChannelInfo] = {
            t: ChannelInfo(t, s, e, counts.get(cid, 0)) for cid, (t, s, e) in topics.items()
        }
        self._topic_of = {cid: t for cid, (t, _s, _e) in topics.items()}
        self.block_topics = frozenset(topics[cid][0] for cid in block_ids)
        return True

    def _records(self, chunks: bool = True) -> Iterator[Rec]:
        """Every record (:func:`cathsense.io.mcap_scan.records`); a cut is noted in
        ``truncated``."""
        data = self._read()
        footer = False
        with self._tolerant(len(data)):
            for rec in records(data, chunks=chunks):
                if rec.op == OP_FOOTER:
                    footer = True
                yield rec
            if not footer:
                self._no_footer()

    def _no_footer(self) -> None:
        self.truncated = f"{self.path}: file ends early (no footer); read up to the last chunk"

    def _read(self) -> bytes:
        try:
            return self.path.read_bytes()
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read: {exc}") from None

    @contextlib.contextmanager
    def _tolerant(self, size: int) -> Iterator[None]:
        """Turn a scan's errors into :class:`RecordingError` (not MCAP) or a note in
        ``truncated`` (a cut or damaged record: what was read before it stays)."""
        try:
            yield
        except ScanError as exc:
            raise RecordingError(f"{self.path}: not an MCAP file ({exc})") from None
        except (EOFError, struct.error, UnicodeDecodeError) as exc:
            self.truncated = (
                f"{self.path}: file ends early ({size} bytes; {exc}); read up to the "
                "last complete chunk"
            )

    def collect(self, topics: Iterable[str]) -> dict[str, list[tuple[int, memoryview]]]:
        """(log_time_ns, data) of every message per topic in ``topics``, in one pass
        (:func:`cathsense.io.mcap_scan.collect`: no per-record objects; with the channel
        ids of the first scan, a chunk is read through its message index)."""
        data = self._read()
        out: dict[str, list[tuple[int, memoryview]]] = {t: [] for t in topics}
        with self._tolerant(len(data)):
            if not collect(data, out, self._topic_of):
                self._no_footer()
        return out

    def raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, memoryview]]:
        """(topic, log_time_ns, data) of every message on ``topics`` (all if None)."""
        wanted = None if topics is None else set(topics)
        chan: dict[int, str] = {}
        for rec in self._records():
            if rec.op == OP_MESSAGE:
                topic = chan.get(rec.fields[0])
                if topic is not None and (wanted is None or topic in wanted):
                    yield topic, rec.fields[1], rec.fields[2]
            elif rec.op == OP_CHANNEL:
                chan[rec.fields[0]] = rec.fields[2]

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, float, dict]]:
        """Yield (topic, t_s, payload) for ``topics`` (all if None), in file order; block
        channels one sample at a time; the Foxglove protobuf channels are left out."""
        for topic, t_ns, data in self.raw(topics):
            spec = BLOCKS.get(topic) if topic in self.block_topics else None
            if spec is not None:
                for t, payload in rows(spec, decode_block(spec, data)):
                    yield topic, t, payload
                continue
            info = self.channels.get(topic)
            if info is not None and info.message_encoding != "json":  # /tf, /scene
                continue
            payload = json.loads(bytes(data))
            yield topic, float(payload.get("t_s", t_ns * 1e-9)), payload

    def columns(self, topic: str, data: Iterable[Any] | None = None) -> dict[str, Any]:
        """A block channel's samples as arrays sorted by time: ``t_s`` (n,), per-unit
        fields (n, N, 3), others (n,), sparse strings as lists (None where unset). An
        (n, …) field of samples in order is a view of its values stored sample-last
        (``a[:, i, j]`` contiguous). ``data``: the channel's messages from
        :meth:`collect` (else the file is read)."""
        spec = BLOCKS.get(topic)
        if spec is None or (topic in self.channels and topic not in self.block_topics):
            raise RecordingError(f"{self.path}: {topic} is not a block channel")
        msgs = self.collect([topic])[topic] if data is None else data
        blocks = [d for _, d in msgs]
        # in one go where every block is regular (else block by block)
        out = decode_blocks(spec, blocks) if blocks else None
        if out is None:
            out = self._columns_by_block(topic, spec, blocks)
        t = out["t_s"]
        if len(t) > 1 and not bool(np.all(t[1:] >= t[:-1])):  # (in order: no sort)
            order = np.argsort(t, kind="stable")
            for k, v in out.items():
                out[k] = [v[i] for i in order] if isinstance(v, list) else v[order]
        return out

    def _columns_by_block(self, topic: str, spec: BlockSpec, blocks: list[Any]) -> dict[str, Any]:
        """:meth:`columns` of blocks decoded one by one, then joined (blocks whose fields
        or unit counts differ, an older writer's; a damaged block's error)."""
        parts = [decode_block(spec, d) for d in blocks]
        out: dict[str, Any] = {}
        for f in spec.fields:
            if f.kind == "count":
                continue
            if f.kind in ("sparse_str", "run_str"):
                out[f.name] = list(chain.from_iterable(p[f.name] for p in parts))
            elif parts:
                out[f.name] = _join(self._units_alike(topic, f.name, parts))
            else:
                shape = (0, 0, f.per_unit)[: 3 if f.per_unit > 1 else 2] if f.per_unit else (0,)
                shape = (0, f.width) if f.width else shape
                out[f.name] = np.zeros(shape, dtype=bool if f.kind == "bool" else float)
        return out

    def _units_alike(self, topic: str, name: str, parts: list[dict[str, Any]]) -> list[Any]:
        """A per-unit field's arrays of every block with one unit count: a derived
        block where no sample set the field (0 units) as NaN (False)."""
        arrs = [p[name] for p in parts]
        counts = {a.shape[1] for a in arrs if a.ndim > 1} - {0}
        if len(counts) > 1:
            raise RecordingError(f"{self.path}: {topic}: {name}: blocks of {sorted(counts)} units")
        if not counts or all(a.ndim < 2 or a.shape[1] for a in arrs):
            return arrs
        n_u = counts.pop()
        return [
            np.full((len(a), n_u, *a.shape[2:]), a.dtype.type(0) if a.dtype == bool else np.nan)
            if a.ndim > 1 and not a.shape[1]
            else a
            for a in arrs
        ]

    def robot(self) -> Robot | None:
        """The robot stored in the log (robot.json), or None."""
        data = self.attachments.get("robot.json")
        if data is None:
            return None
        return robot_from_dict(json.loads(data), source=f"{self.path}:robot.json")

    def settings(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self.metadata.get("settings", {}).items()}


def _join(arrs: list[np.ndarray]) -> np.ndarray:
    """The blocks' arrays of one field joined along the samples; an (n, …) field's
    values stored sample-last, (…, n) contiguous, and returned as an (n, …) view of
    that, so each of its columns is contiguous (:func:`cathsense.io.export.block_table`
    takes them without a copy): one transposing copy instead of a join and a copy."""
    inner = arrs[0].shape[1:]
    if not inner or 0 in inner or any(a.shape[1:] != inner for a in arrs):
        return np.concatenate(arrs)
    n = sum(len(a) for a in arrs)
    dtype = np.result_type(*arrs)
    buf = np.empty((int(np.prod(inner)), n), dtype=dtype)
    at = 0
    for a in arrs:
        k = len(a)
        buf[:, at : at + k] = a.reshape(k, -1).T
        at += k
    return np.moveaxis(buf.reshape(*inner, n), -1, 0)


__all__ = ["ChannelInfo", "LogReader"]
