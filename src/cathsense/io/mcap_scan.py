"""A fast, crash-tolerant scan of an MCAP file's records (the reading half of the format).

The ``mcap`` package's stream reader parses every field through a Python stream object
(~90 µs a record here); this scan reads the file into memory, decompresses each chunk in
one call and unpacks records with ``struct.unpack_from`` on a memoryview (~1 µs a record),
which is what lets ``log export`` run at tens of MB/s. It reads only what
:class:`~cathsense.io.log_reader.LogReader` needs: schemas, channels, messages, metadata
and attachments, in file order, and stops at the first record that is cut or damaged
(a file a crash left behind), saying where.

Format: https://mcap.dev/spec (magic, then records ``opcode u8, length u64, content``;
chunks hold compressed records). The tests check the scan against the ``mcap`` reader.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cathsense.errors import CathsenseError

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 0x07, 0x09, 0x0C, 0x0F
_U8 = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
_HEAD = struct.Struct("<BQH")  # a record's opcode and length, and a message's channel id
_TIME = struct.Struct("<IQ")  # a message's sequence and log time (after the channel id)
_MSG_HEAD = _MSG.size
_MSG_FULL = struct.Struct("<BQHIQ")  # a message record up to its log time
_Sinks = dict[int, "list[tuple[int, memoryview]] | None"]


class ScanError(CathsenseError, ValueError):
    """Not an MCAP file."""


@dataclass(frozen=True)
class Rec:
    """One record: ``op`` and its fields (see the readers below)."""

    op: int
    fields: tuple[Any, ...]


def _string(mv: memoryview, p: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", mv, p)
    p += 4
    return bytes(mv[p : p + n]).decode(), p + n


def _map(mv: memoryview, p: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", mv, p)
    p += 4
    end, out = p + n, {}
    while p < end:
        k, p = _string(mv, p)
        v, p = _string(mv, p)
        out[k] = v
    return out, end


def _decompress(kind: str, data: memoryview, size: int) -> bytes | memoryview:
    if kind == "":
        return data
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(bytes(data)))
    raise ScanError(f"unknown chunk compression {kind!r}")


def records(data: bytes, want_messages: bool = True, chunks: bool = True) -> Iterator[Rec]:
    """Yield schemas ``(id, name, encoding, data)``, channels ``(id, schema_id, topic,
    encoding)``, messages ``(channel_id, log_time_ns, data)``, metadata ``(name, map)``,
    attachments ``(name, data)`` and a final footer; raise :class:`EOFError` (with where)
    at a cut or damaged record after at least the magic. ``chunks=False`` skips the
    chunks (the summary section repeats schemas and channels)."""
    mv = memoryview(data)
    if bytes(mv[:8]) != MAGIC:
        raise ScanError("no MCAP magic at the start")
    yield from _records(mv, 8, len(mv), want_messages, chunks, top=True)


def _records(
    mv: memoryview, p: int, end: int, want: bool, chunks: bool, top: bool
) -> Iterator[Rec]:
    while p < end:
        if p + 9 > end:
            raise EOFError(f"record header cut at byte {p}")
        op, n = _U8.unpack_from(mv, p)
        p += 9
        q = p + n
        if q > end:
            raise EOFError(
                f"record (opcode {op:#x}) at byte {p - 9} cut: {n} bytes, {end - p} left"
            )
        if op == OP_MESSAGE:
            if want:
                cid, _seq, log_time, _pub = _MSG.unpack_from(mv, p)
                yield Rec(op, (cid, log_time, mv[p + _MSG.size : q]))
        elif op == OP_CHUNK and chunks:
            inner = _chunk(mv, p, q)
            yield from _records(inner, 0, len(inner), want, chunks, top=False)
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", mv, p)
            topic, r = _string(mv, p + 4)
            enc, r = _string(mv, r)
            yield Rec(op, (cid, sid, topic, enc))
        elif op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", mv, p)
            name, r = _string(mv, p + 2)
            enc, r = _string(mv, r)
            (dn,) = struct.unpack_from("<I", mv, r)
            yield Rec(op, (sid, name, enc, bytes(mv[r + 4 : r + 4 + dn])))
        elif op == OP_METADATA:
            name, r = _string(mv, p)
            meta, _ = _map(mv, r)
            yield Rec(op, (name, meta))
        elif op == OP_ATTACHMENT:
            name, r = _string(mv, p + 16)
            _media, r = _string(mv, r)
            (dn,) = struct.unpack_from("<Q", mv, r)
            yield Rec(op, (name, bytes(mv[r + 8 : r + 8 + dn])))
        elif op == OP_FOOTER and top:
            yield Rec(op, ())
            return
        p = q


Messages = dict[str, list[tuple[int, memoryview]]]


def collect(data: bytes, out: Messages, channels: Mapping[int, str] | None = None) -> bool:
    """Append ``(log_time_ns, data)`` of every message on the topics keyed in ``out`` to
    their lists, in file order, in one pass that touches nothing else (no record objects;
    a message of another channel costs one ``unpack_from``). True if the footer was
    reached. Raises :class:`EOFError` at a cut or damaged record, as :func:`records`
    does (``out`` keeps what was read before it), :class:`ScanError` if ``data`` is not
    MCAP.

    ``channels`` (every channel id → topic, e.g. from the summary): a chunk followed by
    its message indexes is then read at the wanted messages' offsets only (numpy over
    the index), and not decompressed at all if it holds none of them; a chunk without
    indexes (a crash's last one) or whose index does not match it is walked."""
    mv = memoryview(data)
    if bytes(mv[:8]) != MAGIC:
        raise ScanError("no MCAP magic at the start")
    if channels is None:
        return _collect(mv, 8, len(mv), out, {}, top=True)
    chan = {cid: out.get(topic) for cid, topic in channels.items()}
    return _collect_indexed(mv, out, chan)


def _collect_indexed(mv: memoryview, out: Messages, chan: _Sinks) -> bool:
    """:func:`collect`'s top level where every channel id is known: the records are walked
    first (each chunk with the message index records after it), then the chunks holding
    wanted messages are decompressed and read in file order. (Decompressing in threads
    gained nothing on 2 loaded cores: the page faults of the fresh buffers dominate.)"""
    p, end = 8, len(mv)
    jobs: list[tuple[tuple[int, int], dict[int, memoryview] | None]] = []  # index None: top
    pending: tuple[int, int] | None = None  # the last chunk's content
    index: dict[int, memoryview] = {}  # its message indexes: channel id → entries
    cut: EOFError | None = None
    footer = False
    try:
        while p < end:
            if p + 9 > end:
                raise EOFError(f"record header cut at byte {p}")
            op, n = _U8.unpack_from(mv, p)
            q = p + 9 + n
            if q > end:
                raise EOFError(
                    f"record (opcode {op:#x}) at byte {p} cut: {n} bytes, {end - p - 9} left"
                )
            if op == OP_MESSAGE_INDEX and pending is not None and n >= 6:
                (cid,) = struct.unpack_from("<H", mv, p + 9)
                index[cid] = mv[p + 15 : q]
                p = q
                continue
            if pending is not None:
                jobs.append((pending, index))
                pending, index = None, {}
            if op == OP_CHUNK:
                pending = (p + 9, q)
            elif op in (OP_MESSAGE, OP_CHANNEL):
                jobs.append(((p, q), None))
            elif op == OP_FOOTER:
                footer = True
                break
            p = q
    except EOFError as exc:
        cut = exc
    if pending is not None:  # before a cut, or the file's last record: its index may be
        jobs.append((pending, {}))  # cut or incomplete: walked
    _run(mv, jobs, out, chan)
    if cut is not None:
        raise cut
    return footer


def _run(
    mv: memoryview,
    jobs: list[tuple[tuple[int, int], dict[int, memoryview] | None]],
    out: Messages,
    chan: _Sinks,
) -> None:
    """:func:`_collect_indexed`'s jobs in order (a chunk with an index and none of the
    wanted channels is skipped); raises :class:`EOFError` at the first damaged chunk
    (what came before it is kept)."""
    todo = [
        (span, index)
        for span, index in jobs
        if index is None or not index or any(chan.get(c) is not None for c in index)
    ]
    arena = _Arena(mv, [span for span, index in todo if index is not None])
    for span, index in todo:
        if index is None:
            _collect(mv, *span, out, chan, top=True)
        else:
            _chunk_messages(_chunk(mv, *span, arena), index, out, chan)


_ARENA_MIN, _ARENA_MAX = 1 << 20, 1 << 32  # bytes (tests lower the minimum)


class _Arena:
    """One buffer for the zstd chunks to be decompressed (their sizes from the chunk
    headers), each chunk decompressed into its slice: a large numpy buffer is given
    transparent huge pages, where a bytes object per chunk faults in every fresh 4 kB
    page (measured: ~as long as the decompression itself; the export's largest cost)."""

    def __init__(self, mv: memoryview, spans: list[tuple[int, int]]) -> None:
        sizes = {}
        for p, q in spans:
            head = _chunk_head(mv, p, q)
            if head is not None and head[0] == "zstd":
                sizes[p] = head[1]
        total = sum(sizes.values())
        self._at: dict[int, int] = {}
        self._buf: memoryview | None = None
        if not _ARENA_MIN <= total <= _ARENA_MAX:  # small: no huge pages; huge: damaged
            return
        self._buf = np.empty(total, dtype=np.uint8).data
        at = 0
        for p, size in sizes.items():
            self._at[p] = at
            at += size

    def slice(self, p: int, size: int) -> memoryview | None:
        """The buffer of the chunk whose content starts at ``p`` (None: not in it)."""
        at = self._at.get(p)
        if at is None or self._buf is None:
            return None
        return self._buf[at : at + size]


_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def _chunk_messages(
    inner: memoryview, index: dict[int, memoryview], out: Messages, chan: _Sinks
) -> None:
    """The wanted messages of one decompressed chunk, through its message ``index``
    where it has one."""
    wanted = [cid for cid in index if chan.get(cid) is not None]
    n_wanted = sum(len(index[c]) for c in wanted)
    # through the index when it skips most of the chunk (else the walk is as quick)
    if 3 * n_wanted < sum(map(len, index.values())) and all(
        len(index[c]) % _ENTRY.itemsize == 0 for c in wanted
    ):
        found = _indexed(inner, index, wanted, chan)
        if found is not None:
            for sink, item in found:
                sink.append(item)
            return
    _collect(inner, 0, len(inner), out, chan, top=False)


def _indexed(
    inner: memoryview, index: dict[int, memoryview], wanted: list[int], chan: _Sinks
) -> list[tuple[list[tuple[int, memoryview]], tuple[int, memoryview]]] | None:
    """(sink, message) in file order from the index entries, or None if an entry does
    not point at a message of its channel."""
    offsets = np.concatenate([np.frombuffer(index[c], _ENTRY)["offset"] for c in wanted])
    owners = np.concatenate(
        [np.full(len(index[c]) // _ENTRY.itemsize, c, dtype=np.int64) for c in wanted]
    )
    order = np.argsort(offsets, kind="stable")
    head, end, found = _MSG_FULL.unpack_from, len(inner), []
    for o, c in zip(offsets[order].tolist(), owners[order].tolist(), strict=True):
        if o + _MSG_FULL.size > end:
            return None
        op, n, cid, _seq, log_time = head(inner, o)
        if op != OP_MESSAGE or cid != c or o + 9 + n > end:
            return None
        sink = chan[cid]
        assert sink is not None
        found.append((sink, (log_time, inner[o + 9 + _MSG_HEAD : o + 9 + n])))
    return found


def _collect(
    mv: memoryview,
    p: int,
    end: int,
    out: Messages,
    chan: _Sinks,
    top: bool,
) -> bool:
    """The loop of :func:`collect` over ``mv[p:end]``; True at the footer. ``chan`` maps
    a channel id to its topic's list in ``out`` (None: not wanted)."""
    head, tail, stamp = _HEAD.unpack_from, _U8.unpack_from, _TIME.unpack_from
    while p < end:
        if p + 11 <= end:
            op, n, cid = head(mv, p)
        elif p + 9 <= end:
            op, n = tail(mv, p)
            cid = -1
        else:
            raise EOFError(f"record header cut at byte {p}")
        q = p + 9 + n
        if q > end:
            raise EOFError(
                f"record (opcode {op:#x}) at byte {p} cut: {n} bytes, {end - p - 9} left"
            )
        if op == OP_MESSAGE:
            sink = chan.get(cid)
            if sink is not None:
                sink.append((stamp(mv, p + 11)[1], mv[p + 9 + _MSG_HEAD : q]))
        elif op == OP_CHUNK:
            inner = _chunk(mv, p + 9, q)
            _collect(inner, 0, len(inner), out, chan, top=False)
        elif op == OP_CHANNEL:
            topic, _ = _string(mv, p + 13)
            chan[cid] = out.get(topic)
        elif op == OP_FOOTER and top:
            return True
        p = q
    return False


def _chunk_head(mv: memoryview, p: int, q: int) -> tuple[str, int, int, int] | None:
    """A chunk record's (compression, uncompressed size, records' start, their
    length), None where the header is cut."""
    try:
        _t0, _t1, size, _crc = _CHUNK.unpack_from(mv, p)
        kind, r = _string(mv, p + _CHUNK.size)
        (nrec,) = struct.unpack_from("<Q", mv, r)
    except (struct.error, UnicodeDecodeError):
        return None
    return kind, size, r + 8, nrec


def _chunk(mv: memoryview, p: int, q: int, arena: _Arena | None = None) -> memoryview:
    """A chunk record's content ``mv[p:q]`` decompressed (into its slice of ``arena``
    where it has one)."""
    _t0, _t1, size, _crc = _CHUNK.unpack_from(mv, p)
    kind, r = _string(mv, p + _CHUNK.size)
    (nrec,) = struct.unpack_from("<Q", mv, r)
    r += 8
    if r + nrec > q:
        raise EOFError(f"chunk at byte {p - 9} damaged")
    into = arena.slice(p, size) if arena is not None and kind == "zstd" else None
    try:
        if into is not None:
            got = _zstd_into(mv[r : r + nrec], into)
            if got is not None:
                return got
        return memoryview(_decompress(kind, mv[r : r + nrec], size))
    except ScanError:
        raise
    except Exception as exc:  # zstd/lz4 errors on a damaged chunk
        raise EOFError(f"chunk at byte {p - 9} damaged ({exc})") from None


def _zstd_into(data: memoryview, into: memoryview) -> memoryview | None:
    """``data`` (one zstd frame) decompressed into ``into``: the part written, or None
    where the frame holds more than ``into`` (then decompressed as before: a chunk's
    header that understates its size)."""
    import zstandard

    with zstandard.ZstdDecompressor().stream_reader(data) as reader:
        n = 0
        while n < len(into):
            k = reader.readinto(into[n:])
            if not k:
                return into[:n]
            n += k
        if reader.read(1):
            return None
    return into


__all__ = [
    "MAGIC",
    "OP_ATTACHMENT",
    "OP_CHANNEL",
    "OP_FOOTER",
    "OP_MESSAGE",
    "OP_METADATA",
    "OP_SCHEMA",
    "Messages",
    "Rec",
    "ScanError",
    "collect",
    "records",
]
