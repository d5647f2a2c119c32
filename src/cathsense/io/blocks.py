"""Blocks of 1 kHz samples as protobuf messages (:data:`cathsense.io.mcap_schema.BLOCKS`).

Encoding and decoding are written against the protobuf wire format directly: a packed
``repeated double`` is a tag, a length and the little-endian float64s, so a block is
built with one ``ndarray.tobytes`` per column and read back with one ``np.frombuffer``
(no per-sample Python work; what makes ``log export`` fast). The schema stored in the
file is a standard ``FileDescriptorSet``, so any protobuf reader (Foxglove, the ``mcap``
protobuf decoder) reads the same messages; ``tests/io`` checks the two agree.

    buf = BlockBuffer(BLOCKS["/robot/tensions"])
    buf.add(t_s, {"tensions_N": T})            # T (N, 3)
    data = buf.take()                            # bytes of one TensionsBlock
    cols = decode_block(BLOCKS["/robot/tensions"], data)   # {"t_s": (n,), "tensions_N": (n, N, 3)}
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.io.mcap_schema import EXTRA, BlockField, BlockSpec, to_jsonable

_DTYPES = {"f64": "<f8", "f32": "<f4", "u64": "<u8", "i64": "<i8", "bool": "u1"}
UNSET_INT = -1  # an optional integer field's "not set" (read back as None)


class BlockError(CathsenseError, ValueError):
    """A block message that does not match its schema."""


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _read_varint(data: bytes | memoryview, pos: int) -> tuple[int, int]:
    shift = result = 0
    end = len(data)
    while pos < end:
        b = data[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, pos
        shift += 7
    raise BlockError("truncated varint")


def _field_bytes(number: int, payload: bytes) -> bytes:
    return _varint((number << 3) | 2) + _varint(len(payload)) + payload


class BlockBuffer:
    """Samples of one block channel gathered until :meth:`take` encodes them."""

    def __init__(self, spec: BlockSpec) -> None:
        self.spec = spec
        self._cols: dict[str, list[Any]] = {f.name: [] for f in spec.fields if f.kind != "count"}
        self.n_units = 0
        self.first_t_s: float | None = None

    def __len__(self) -> int:
        return len(self._cols["t_s"])

    def add(self, t_s: float, payload: Mapping[str, Any]) -> None:
        """One sample: ``payload`` holds every field but ``t_s`` (sparse strings: None;
        a derived block's missing or None fields: NaN, 0 or False, optional integers
        :data:`UNSET_INT`; its keys outside the schema: JSON in ``extra_json``)."""
        if self.first_t_s is None:
            self.first_t_s = t_s
        self._cols["t_s"].append(t_s)
        for f in self.spec.fields:
            if f.kind == "count" or f.name == "t_s":
                continue
            v = payload.get(f.name)
            col = self._cols[f.name]
            if f.per_unit:
                col.append(self._per_unit(f, v))
            elif f.width:
                a = np.full(f.width, np.nan) if v is None else np.asarray(v, dtype=np.float64)
                if a.shape != (f.width,):
                    raise BlockError(
                        f"{self.spec.topic}: {f.name}: shape {a.shape}, expected ({f.width},)"
                    )
                col.append(a)
            elif f.name == EXTRA and f.kind == "sparse_str":
                extra = {k: x for k, x in payload.items() if k not in self._names}
                col.append(json.dumps(to_jsonable(extra), separators=(",", ":")) if extra else None)
            elif f.kind in ("sparse_str", "run_str"):
                col.append(v)
            elif f.kind == "bool":
                col.append(bool(v))
            elif f.kind in ("u64", "i64"):
                col.append(int(v) if v is not None else (UNSET_INT if f.optional else 0))
            else:
                col.append(np.nan if v is None else float(v))

    @functools.cached_property
    def _names(self) -> frozenset[str]:
        return frozenset(f.name for f in self.spec.fields)

    def _per_unit(self, f: BlockField, v: Any) -> np.ndarray | None:
        if v is None and not self.spec.raw:
            return None  # NaN (False) once the block's unit count is known
        a = np.asarray(v, dtype=bool if f.kind == "bool" else np.float64)
        # per_unit 1: (N,); else (N, per_unit)
        if a.shape[1:] != ((f.per_unit,) if f.per_unit > 1 else ()) or a.ndim == 0:
            want = f"(N, {f.per_unit})" if f.per_unit > 1 else "(N,)"
            raise BlockError(f"{self.spec.topic}: {f.name}: shape {a.shape}, expected {want}")
        if not self.n_units:
            self.n_units = a.shape[0]
        elif a.shape[0] != self.n_units:
            raise BlockError(
                f"{self.spec.topic}: {f.name}: {a.shape[0]} units, the block has {self.n_units}"
            )
        return a

    def take(self) -> bytes:
        """Encode the gathered samples (and start an empty block)."""
        out = []
        for f in self.spec.fields:
            if f.kind == "count":
                if self.n_units:
                    out.append(_varint(f.number << 3) + _varint(self.n_units))
                continue
            col = self._cols[f.name]
            if not col:
                continue
            if f.kind == "sparse_str":
                for k, text in enumerate(col):
                    if text:
                        out.append(_field_bytes(f.number, _varint(k)))
                        out.append(_field_bytes(f.number + 1, str(text).encode()))
                continue
            if f.kind == "run_str":  # where it changes ("" = None)
                last: Any = ...
                for k, text in enumerate(col):
                    if text != last:
                        out.append(_field_bytes(f.number, _varint(k)))
                        out.append(_field_bytes(f.number + 1, str(text or "").encode()))
                        last = text
                continue
            dtype = _DTYPES[f.kind]
            if f.per_unit:
                if not self.n_units:
                    continue  # no sample set it: (n, 0, k)
                shape = (self.n_units, f.per_unit) if f.per_unit > 1 else (self.n_units,)
                fill = np.full(shape, False if f.kind == "bool" else np.nan)
                arr = np.stack([fill if a is None else a for a in col])
            else:
                arr = np.stack(col) if f.width else np.asarray(col)
            out.append(_field_bytes(f.number, arr.astype(dtype).tobytes()))
        self._cols = {k: [] for k in self._cols}
        self.first_t_s = None
        return b"".join(out)


def _fields(data: bytes | memoryview) -> Iterator[tuple[int, int, Any]]:
    """(number, wire type, value): value is a memoryview for length-delimited fields."""
    mv = memoryview(data)
    pos, end = 0, len(mv)
    varint = _read_varint
    while pos < end:
        key = mv[pos]
        if key < 0x80:  # (a one-byte key: every field of the block schemas)
            pos += 1
        else:
            key, pos = varint(mv, pos)
        number, wt = key >> 3, key & 7
        if wt == 2:
            n, pos = varint(mv, pos)
            if pos + n > end:
                raise BlockError("truncated field")
            yield number, wt, mv[pos : pos + n]
            pos += n
        elif wt == 0:
            value, pos = varint(mv, pos)
            yield number, wt, value
        elif wt == 1:
            yield number, wt, mv[pos : pos + 8]
            pos += 8
        elif wt == 5:
            yield number, wt, mv[pos : pos + 4]
            pos += 4
        else:
            raise BlockError(f"wire type {wt} not used by block messages")


_Layout = tuple[dict[int, BlockField], dict[int, str]]
_LAYOUTS: dict[int, tuple[BlockSpec, _Layout]] = {}  # id(spec) → (spec, its layout)


def _layout(spec: BlockSpec) -> _Layout:
    """A spec's fields by number, and its strings' text field numbers → names (kept per
    spec object: a spec's hash walks all its fields)."""
    got = _LAYOUTS.get(id(spec))
    if got is not None and got[0] is spec:
        return got[1]
    by_number = {f.number: f for f in spec.fields}
    text_of = {f.number + 1: f.name for f in spec.fields if f.kind in ("sparse_str", "run_str")}
    if len(_LAYOUTS) > 256:
        _LAYOUTS.clear()
    _LAYOUTS[id(spec)] = (spec, (by_number, text_of))
    return by_number, text_of


def decode_block(spec: BlockSpec, data: bytes | memoryview) -> dict[str, Any]:
    """A block's columns: ``t_s`` (n,), per-unit fields (n, N, 3) ((n, N) for one value
    per unit), per-sample vectors (n, width), others (n,); sparse strings as a list of n
    (None where unset)."""
    by_number, text_of = _layout(spec)
    raw: dict[str, Any] = {}
    n_units = 0
    idx: dict[str, list[int]] = {}
    texts: dict[str, list[str]] = {}
    for number, _wt, value in _fields(data):
        name = text_of.get(number)
        if name is not None:
            texts.setdefault(name, []).append(bytes(value).decode())
            continue
        f = by_number.get(number)
        if f is None:
            continue  # a newer writer's field
        if f.kind == "count":
            n_units = int(value)
        elif f.kind in ("sparse_str", "run_str"):
            idx.setdefault(f.name, []).extend(_sample_indexes(value))
        else:
            dtype = _DTYPES[f.kind]
            arr = np.frombuffer(value, dtype=dtype)
            if f.kind == "bool":
                arr = arr.astype(bool)
            elif f.kind == "f32":
                arr = arr.astype(np.float64)
            raw[f.name] = arr
    t = raw.get("t_s", np.zeros(0))
    n = len(t)
    out: dict[str, Any] = {"t_s": t}
    for f in spec.fields:
        if f.kind in ("count",) or f.name == "t_s":
            continue
        if f.kind in ("sparse_str", "run_str"):
            out[f.name] = _strings(f, idx.get(f.name, []), texts.get(f.name, []), n)
            continue
        a = raw.get(f.name)
        if a is None:
            a = np.zeros(0, dtype=bool if f.kind == "bool" else float)
        if f.per_unit:
            if n_units <= 0 and a.size == 0 and not spec.raw:
                n_units = 0  # no sample set it
            elif n_units <= 0 or a.size != n * n_units * f.per_unit:
                raise BlockError(
                    f"{spec.topic}: {f.name}: {a.size} values for {n} samples of {n_units} units"
                )
            a = a.reshape((n, n_units) if f.per_unit == 1 else (n, n_units, f.per_unit))
        elif a.size != n * max(f.width, 1):
            if a.size == 0:
                a = _unset(f, n)
            else:
                raise BlockError(
                    f"{spec.topic}: {f.name}: {a.size} values for {n} samples"
                    + (f" of {f.width}" if f.width else "")
                )
        elif f.width:
            a = a.reshape(n, f.width)
        out[f.name] = a
    return out


def _sample_indexes(value: bytes | memoryview) -> list[int]:
    """A string field's packed sample indexes."""
    v = bytes(value)
    p, at = 0, []
    while p < len(v):
        k, p = _read_varint(v, p)
        at.append(k)
    return at


def _strings(f: BlockField, at: list[int], texts: list[str], n: int) -> list[str | None]:
    """A string field's n values from its sample indexes ``at`` and their ``texts``: a
    sparse string where set (None elsewhere), a run string from each index to the next."""
    col: list[str | None] = [None] * n
    if f.kind == "sparse_str":
        for k, text in zip(at, texts, strict=False):
            if k < n:
                col[k] = text
        return col
    for r, (k, text) in enumerate(zip(at, texts, strict=False)):
        end = min(at[r + 1], n) if r + 1 < len(at) else n
        if k < end:
            col[k:end] = [text or None] * (end - k)
    return col


def decode_blocks(spec: BlockSpec, blocks: Sequence[bytes | memoryview]) -> dict[str, Any] | None:
    """The columns of one channel's ``blocks`` joined along the samples, as
    :func:`decode_block` of each would give them joined, with an (n, …) field a view of
    its values stored sample-last (``a[:, i, j]`` contiguous): one copy of each field
    into its column, no per-block arrays. None where a block is not regular (a field
    missing or of another size, unit counts that differ between blocks): the caller
    then decodes block by block (where the errors are told)."""
    text_of = _layout(spec)[1]
    numeric = [
        f
        for f in spec.fields
        if f.kind not in ("count", "sparse_str", "run_str") and f.name != "t_s"
    ]
    strings = [f for f in spec.fields if f.kind in ("sparse_str", "run_str")]
    string_of = {f.number: f for f in strings}
    unit_fields = any(f.per_unit for f in numeric)
    views: dict[int, list[Any]] = {f.number: [] for f in numeric}
    str_cols: dict[str, list[str | None]] = {f.name: [] for f in strings}
    lengths: list[int] = []
    units = -1
    t_views: list[Any] = []
    for data in blocks:
        got: dict[int, Any] = {}
        at: dict[str, list[int]] = {}
        texts: dict[str, list[str]] = {}
        for number, wt, value in _fields(data):
            if wt != 2:
                got[number] = value
            elif number in text_of:
                texts.setdefault(text_of[number], []).append(bytes(value).decode())
            elif number in string_of:
                at.setdefault(string_of[number].name, []).extend(_sample_indexes(value))
            else:
                got[number] = value
        t = got.get(1)
        if t is None or len(t) % 8:
            return None
        n = len(t) // 8
        if unit_fields:
            count = got.get(2)
            if not isinstance(count, int) or count <= 0 or units not in (-1, count):
                return None
            units = count
        for f in numeric:
            v = got.get(f.number)
            per = units * f.per_unit if f.per_unit else max(f.width, 1)
            if not isinstance(v, memoryview) or len(v) != n * per * _SIZES[f.kind]:
                return None
            views[f.number].append(v)
        for f in strings:
            if f.name in at or f.name in texts:
                str_cols[f.name] += _strings(f, at.get(f.name, []), texts.get(f.name, []), n)
            else:
                str_cols[f.name] += [None] * n
        t_views.append(t)
        lengths.append(n)
    out: dict[str, Any] = {"t_s": _joined(t_views, "<f8", np.float64, lengths, ())}
    for f in spec.fields:
        if f.kind in ("sparse_str", "run_str"):
            out[f.name] = str_cols[f.name]
        elif f.number in views:
            if f.per_unit:
                inner: tuple[int, ...] = (units, f.per_unit) if f.per_unit > 1 else (units,)
            else:
                inner = (f.width,) if f.width else ()
            dtype = np.float64 if f.kind == "f32" else bool if f.kind == "bool" else None
            out[f.name] = _joined(
                views[f.number], _DTYPES[f.kind], dtype or np.dtype(_DTYPES[f.kind]), lengths, inner
            )
    return out


_SIZES = {k: np.dtype(v).itemsize for k, v in _DTYPES.items()}


def _joined(
    views: list[Any], stored: str, dtype: Any, lengths: list[int], inner: tuple[int, ...]
) -> np.ndarray:
    """One field's values of every block (``views``, ``lengths`` samples each) as one
    (n, *inner) array of ``dtype``, stored sample-last where ``inner`` is not empty."""
    n = sum(lengths)
    parts = [np.frombuffer(v, dtype=stored) for v in views]
    if not inner:
        out = np.empty(n, dtype=dtype)
        if parts:
            np.concatenate(parts, out=out, casting="unsafe")
        return out
    size = int(np.prod(inner))
    buf = np.empty((size, n), dtype=dtype)
    if parts:
        shaped = [a.reshape(k, size) for a, k in zip(parts, lengths, strict=True)]
        np.concatenate(shaped, axis=0, out=buf.T, casting="unsafe")
    return np.moveaxis(buf.reshape(*inner, n), -1, 0)


def _unset(f: BlockField, n: int) -> np.ndarray:
    """A field no sample set (an older writer's block): NaN, 0/False or unset."""
    if f.kind == "bool":
        return np.zeros(n, dtype=bool)
    if f.kind in ("u64", "i64") and not f.optional:
        return np.zeros(n, dtype=np.uint64 if f.kind == "u64" else np.int64)
    if f.kind == "i64":
        return np.full(n, UNSET_INT, dtype=np.int64)
    if f.optional:
        return np.full((n, f.width) if f.width else n, np.nan)
    raise BlockError(f"{f.name}: no values")


def block_length(data: bytes | memoryview) -> int:
    """Samples in a block (read from ``t_s``'s length, without decoding)."""
    for number, wt, value in _fields(data):
        if number == 1 and wt == 2:
            return len(value) // 8
    return 0


def rows(spec: BlockSpec, cols: Mapping[str, Any]) -> Iterator[tuple[float, dict[str, Any]]]:
    """A decoded block as per-sample ``(t_s, payload)`` with nested lists (as the JSON
    channels were read): optional fields None where unset, ``extra_json``'s keys merged."""
    names = [f.name for f in spec.fields if f.kind != "count" and f.name not in ("t_s", EXTRA)]
    lists = {f.name: _listed(spec, f, cols[f.name]) for f in spec.fields if f.name in names}
    extra = next((cols[f.name] for f in spec.fields if f.name == EXTRA), None)
    for k, t in enumerate(cols["t_s"].tolist()):
        payload = {"t_s": t, **{name: lists[name][k] for name in names}}
        if extra is not None and extra[k]:
            payload.update(json.loads(extra[k]))
        yield t, payload


def _listed(spec: BlockSpec, f: BlockField, v: Any) -> list[Any]:
    """A column as per-sample values; in a derived block NaN reads as None (as its JSON
    did), an optional field's unset sample as None."""
    if not isinstance(v, np.ndarray):
        return list(v)
    if f.kind == "i64" and f.optional:
        return [None if x == UNSET_INT else x for x in v.tolist()]
    if f.per_unit and v.ndim > 1 and not v.shape[1]:
        return [None] * len(v)  # no sample of the block set it
    if spec.raw or v.dtype.kind != "f":
        return list(v.tolist())
    nan = np.isnan(v)
    if not nan.any():
        return list(v.tolist())
    obj = v.astype(object)
    obj[nan] = None
    out = obj.tolist()
    if f.optional:
        unset = [bool(u) for u in np.all(nan.reshape(len(v), -1), axis=1).tolist()]
        out = [None if u else x for x, u in zip(out, unset, strict=True)]
    return list(out)


__all__ = [
    "UNSET_INT",
    "BlockBuffer",
    "BlockError",
    "block_length",
    "decode_block",
    "decode_blocks",
    "rows",
]
