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
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from cathsense.errors import CathsenseError

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 0x09, 0x0C, 0x0F
_U8 = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")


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

        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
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
            _t0, _t1, size, _crc = _CHUNK.unpack_from(mv, p)
            kind, r = _string(mv, p + _CHUNK.size)
            (nrec,) = struct.unpack_from("<Q", mv, r)
            r += 8
            if r + nrec > q:
                raise EOFError(f"chunk at byte {p - 9} damaged")
            try:
                inner = memoryview(_decompress(kind, mv[r : r + nrec], size))
            except ScanError:
                raise
            except Exception as exc:  # zstd/lz4 errors on a damaged chunk
                raise EOFError(f"chunk at byte {p - 9} damaged ({exc})") from None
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


__all__ = [
    "MAGIC",
    "OP_ATTACHMENT",
    "OP_CHANNEL",
    "OP_FOOTER",
    "OP_MESSAGE",
    "OP_METADATA",
    "OP_SCHEMA",
    "Rec",
    "ScanError",
    "records",
]
