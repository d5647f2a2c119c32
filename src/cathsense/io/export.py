"""A recording's channels as flat tables, written as CSV or Parquet (``cathsense log export``).

A :data:`Table` maps a column name to its n values: a numpy array (float, int, bool), a
list (str, float, int, bool or None) or a ``pyarrow.Array``. Block channels flatten their
(n, N, 3) fields to ``name_i_j`` (:func:`block_table`); a JSON channel's messages become
one column per key, numeric lists spread over ``key_i`` / ``key_i_j`` columns
(:func:`json_table`).

:func:`json_messages_table` parses a JSON channel in one call to Arrow's JSON reader (the
messages joined as newline-delimited JSON; ~4× ``json.loads`` per message) and builds the
same columns as :func:`json_table` from the Arrow arrays; messages outside what that
path reproduces exactly (objects in values, ragged lists, mixed types, strings Arrow
reads as timestamps, …) go through :func:`json_table`. :class:`TableWriter` (and
:func:`write_tables`) writes several tables at once in threads (Arrow's writers release
the GIL); Parquet with the codec asked for (:mod:`cathsense.io.parquet_codecs`: snappy
by default).
"""

from __future__ import annotations

import csv
import importlib
import json
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.io.csv_text import TextCache, csv_ready
from cathsense.io.mcap_schema import EXTRA
from cathsense.io.parquet_codecs import PARQUET_CODECS, PARQUET_COMPRESSION

Table = dict[str, Any]  # column name → (n,) array (float, int, bool), list, or pyarrow.Array


class ExportError(CathsenseError, ValueError):
    """A table that cannot be written as asked (the message names the file)."""


def block_table(cols: dict[str, Any]) -> Table:
    """A block channel's columns flattened: (n, N, 3) → ``name_i_j``, (n, 3) → ``name_i``
    (0-based; no copy where the field is stored sample-last, as
    :meth:`~cathsense.io.log_reader.LogReader.columns` gives it); ``extra_json`` (keys
    outside the block's schema) as :func:`json_table`'s columns of those keys (none
    where no sample has any)."""
    out: Table = {}
    for name, v in cols.items():
        if isinstance(v, np.ndarray) and v.ndim >= 2:
            by_column = np.ascontiguousarray(np.moveaxis(v, 0, -1))  # (N, 3, n): rows in place
            for idx in np.ndindex(*v.shape[1:]):
                out[name + "".join(f"_{i}" for i in idx)] = by_column[idx]
        elif name == EXTRA:
            if any(v):
                extra = json_table([json.loads(x) if x else {} for x in v])
                out.update({k: c for k, c in extra.items() if k not in out})
        else:
            out[name] = v
    return out


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, list):
        for k, v in enumerate(value):
            _flatten(f"{prefix}_{k}", v, out)
    elif isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}_{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value


def json_table(items: list[dict[str, Any]]) -> Table:
    """JSON messages as columns, one key at a time (keys in order of first appearance):
    numeric lists of one shape through numpy, (n, *shape) → ``key_i…`` (None → NaN, a
    missing key → NaN), everything else through the generic flattening."""
    keys: dict[str, None] = {}
    for item in items:
        keys.update(dict.fromkeys(item))
    out: Table = {}
    for key in keys:
        vals = [m.get(key) for m in items]
        sample = next((v for v in vals if v is not None), None)
        if isinstance(sample, list):
            try:
                fill = np.full(np.shape(sample), np.nan)
                arr = np.array([fill if v is None else v for v in vals], dtype=float)
            except (ValueError, TypeError):
                arr = None
            if arr is not None and arr.ndim >= 2:
                flat = arr.reshape(len(vals), -1)
                for c, idx in enumerate(np.ndindex(*arr.shape[1:])):
                    out[key + "".join(f"_{i}" for i in idx)] = flat[:, c]
                continue
        if isinstance(sample, list | dict):
            rows: list[dict[str, Any]] = []
            for v in vals:
                f: dict[str, Any] = {}
                _flatten(key, v, f)
                rows.append(f)
            sub: dict[str, None] = {}
            for r in rows:
                sub.update(dict.fromkeys(r))
            out.update({k: [r.get(k) for r in rows] for k in sub})
        else:
            out[key] = vals
    return out


def json_messages_table(messages: Sequence[bytes | memoryview]) -> Table:
    """:func:`json_table` of the JSON ``messages`` (one object each), through Arrow's
    JSON reader where pyarrow is installed and the messages allow it."""
    table = arrow_json_table(messages) if messages else None
    if table is None:
        table = json_table([json.loads(bytes(m)) for m in messages])
    return table


def arrow_json_table(messages: Sequence[bytes | memoryview]) -> Table | None:
    """The columns of :func:`json_table` from one Arrow parse of the JSON ``messages``
    (one object each), or None where this path would not give the same columns and
    values, or pyarrow is missing. (Integers beyond 64 bits, which :func:`write_table`
    cannot write from :func:`json_table`'s lists, come out as floats.)"""
    try:
        import pyarrow as pa
        import pyarrow.json as pj
    except ImportError:
        return None
    text = b"\n".join(messages)
    if len(text) >= 2**31 - 1:  # Arrow's block size limit: one block keeps one schema
        return None
    if b"NaN" in text or b"Infinity" in text:  # Python's extension: NaN in an int column…
        return None
    try:
        parsed = pj.read_json(
            pa.py_buffer(text),
            read_options=pj.ReadOptions(use_threads=False, block_size=len(text) + 1),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None  # mixed types, numbers too large, a duplicated key, …
    n = len(messages)
    if parsed.num_rows != n:  # an empty message (skipped as a blank line)
        return None
    try:
        return _arrow_columns(parsed, n)
    except pa.ArrowException:  # an Arrow corner case: the per-message path
        return None


def _arrow_columns(parsed: Any, n: int) -> Table | None:
    """:func:`arrow_json_table`'s columns from the parsed ``pyarrow.Table``."""
    import pyarrow as pa

    out: Table = {}
    for name, chunked in zip(parsed.column_names, parsed.columns, strict=True):
        col = chunked.chunk(0) if chunked.num_chunks == 1 else chunked.combine_chunks()
        kind = col.type
        if pa.types.is_list(kind):
            dense = _dense_lists(col, n)
            if dense is None:
                return None
            flat = dense.reshape(n, -1)
            for c, idx in enumerate(np.ndindex(*dense.shape[1:])):
                out[name + "".join(f"_{i}" for i in idx)] = flat[:, c]
        elif pa.types.is_float64(kind):
            v = col.to_numpy(zero_copy_only=False)  # null → NaN
            out[name] = pa.array(v, mask=~np.isfinite(v))  # as json_table: non-finite → None
        elif (
            pa.types.is_int64(kind)
            or pa.types.is_boolean(kind)
            or pa.types.is_string(kind)
            or pa.types.is_null(kind)
        ):
            out[name] = col
        else:  # objects (struct), timestamps: the generic path's columns
            return None
    return out


def _dense_lists(col: Any, n: int) -> np.ndarray | None:
    """A (nested) list column of one shape as a float array (n, *shape), NaN where the
    list is null or an element is null; None if the shapes differ, an inner list is
    null or the elements are not numbers (bool counts, as for numpy)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    # Arrow's JSON reader builds invalid offsets for a null inside a nested list (a
    # null list in a list): full validation catches them (ArrowInvalid)
    col.validate(full=True)
    valid = col.is_valid().to_numpy(zero_copy_only=False)
    shape: list[int] = []
    cur = col
    count = int(valid.sum())  # lists expected at this level
    while pa.types.is_list(cur.type):
        if shape and (len(cur) != count or cur.null_count):  # an inner level
            return None
        lengths = pc.unique(pc.list_value_length(cur).drop_null()).to_pylist()
        if len(lengths) != 1:
            return None
        shape.append(int(lengths[0]))
        count *= shape[-1]
        cur = cur.flatten()  # the values of the valid lists
    kind = cur.type
    size = count
    if pa.types.is_null(kind):  # (a null array's flatten keeps no length to trust)
        values = np.full(size, np.nan)
    elif pa.types.is_float64(kind) or pa.types.is_int64(kind) or pa.types.is_boolean(kind):
        values = pc.cast(cur, pa.float64(), safe=False).to_numpy(zero_copy_only=False)
    else:
        return None
    if len(values) != size:
        return None
    dense = np.full((n, *shape), np.nan)
    if dense.size:
        dense[valid] = values.reshape(-1, *shape)
    return dense


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def write_table(
    table: Table,
    path: Path,
    fmt: str,
    cache: TextCache | None = None,
    compression: str = PARQUET_COMPRESSION,
) -> None:
    """Write ``table`` as CSV (floats in shortest round-trip form, NaN and None empty,
    booleans 1/0) or Parquet (``compression``: one of :data:`PARQUET_CODECS`; NaN and
    None null). Without pyarrow, CSV through the ``csv`` module (``pyarrow.Array``
    columns need pyarrow). ``cache``: the float columns already formatted by this export
    (:mod:`cathsense.io.csv_text`)."""
    try:
        import pyarrow as pa
    except ImportError:
        pa = None
    if pa is None:
        if fmt == "parquet":
            raise ExportError(f"{path}: --parquet needs pyarrow: pip install cathsense[export]")
        cols = [np.asarray(v).tolist() if isinstance(v, np.ndarray) else v for v in table.values()]
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(table)
            for row in zip(*cols, strict=True):
                w.writerow([_fmt(v) for v in row])
        return
    t = pa.table({k: _arrow_column(v, fmt) for k, v in table.items()})
    if fmt == "parquet":
        import pyarrow.parquet as pq

        # a dictionary for text columns only: hashing every number (floats, counters)
        # was ~30 % of the writer's time; the codec then does most of what the
        # dictionary did for held or quantised values (snappy files ~1.4x larger, zstd
        # as small). Without a codec it is the only compression: kept for every column
        # (a small dictionary page: columns of many values give up on it early)
        if compression == "none":
            coded: bool | list[str] = True
        else:
            coded = [c.name for c in t.schema if pa.types.is_string(c.type)]
        # statistics (min/max per row group, for readers' filters) of the time only, and
        # values handed to the encoder 64k at a time: ~15 % of the writer's time less
        stats = [c for c in ("t_s",) if c in t.column_names]
        pq.write_table(
            t, path, compression=compression, use_dictionary=coded,
            dictionary_pagesize_limit=1 << 13, write_statistics=stats,
            write_batch_size=1 << 16,
        )  # fmt: skip
        return
    import pyarrow.csv as pc

    t, quoting = csv_ready(t, cache)
    with open(path, "wb") as f:
        f.write((",".join(table) + "\n").encode())
        pc.write_csv(t, f, pc.WriteOptions(include_header=False, quoting_style=quoting))


def _arrow_column(v: Any, fmt: str) -> Any:
    """One column as a ``pyarrow.Array``: NaN and non-finite list floats → null, booleans
    as 1/0 for CSV, a list of mixed kinds as text."""
    import pyarrow as pa

    if isinstance(v, pa.Array):
        if fmt == "csv" and pa.types.is_boolean(v.type):
            return v.cast(pa.int8())
        return v
    if isinstance(v, np.ndarray):
        if v.dtype == bool and fmt == "csv":
            v = v.astype(np.int8)
        # (min is NaN iff a value is: one pass, no mask array)
        nan = v.dtype.kind == "f" and len(v) > 0 and bool(np.isnan(v.min()))
        return pa.array(v, from_pandas=nan)  # NaN → null (without a NaN: no copy)
    if v.count(None) == len(v):
        return pa.nulls(len(v))
    vals = [(int(x) if fmt == "csv" else x) if isinstance(x, bool) else x for x in v]
    vals = [None if isinstance(x, float) and not math.isfinite(x) else x for x in vals]
    try:
        return pa.array(vals)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: as text
        return pa.array([None if x is None else str(x) for x in vals])


def _import_arrow() -> None:
    """Import pyarrow's modules in this thread: their first import in several threads
    at once races (``No function registered with name: cast``)."""
    try:
        for name in ("compute", "csv", "json", "parquet"):
            importlib.import_module(f"pyarrow.{name}")
    except ImportError:
        return
    import pyarrow as pa
    import pyarrow.compute as pc

    pc.cast(pa.array([True]), pa.int8())


def _write_job(
    make: Callable[[], Table], path: Path, fmt: str, cache: TextCache, compression: str
) -> None:
    write_table(make(), path, fmt, cache, compression)


class TableWriter:
    """Builds and writes tables in threads, several at once (the Arrow parts release
    the GIL), from the first :meth:`submit` on, in the order submitted; leaving the
    ``with`` block waits for them all and raises the first error."""

    def __init__(
        self, fmt: str, workers: int | None = None, compression: str = PARQUET_COMPRESSION
    ) -> None:
        self.fmt = fmt
        self.compression = compression
        self._workers = workers or max(1, min(os.cpu_count() or 1, 4))
        self._cache = TextCache()  # a column in several tables (t_s, …) is formatted once
        self._futures: list[Future[None]] = []
        self._pool: ThreadPoolExecutor | None = None

    def __enter__(self) -> TableWriter:
        _import_arrow()
        self._pool = ThreadPoolExecutor(max_workers=self._workers)
        return self

    def submit(self, make: Callable[[], Table], path: Path) -> None:
        assert self._pool is not None, "TableWriter.submit outside its with block"
        self._futures.append(
            self._pool.submit(_write_job, make, path, self.fmt, self._cache, self.compression)
        )

    def __exit__(self, *exc: object) -> None:
        assert self._pool is not None
        self._pool.shutdown(wait=True)
        self._pool = None
        if exc[0] is None:
            for fut in self._futures:
                fut.result()


def write_tables(jobs: Sequence[tuple[Callable[[], Table], Path]], fmt: str) -> None:
    """Build and write each ``(make_table, path)`` job, several at once in threads (the
    Arrow parts release the GIL); the first error is raised once all have finished."""
    with TableWriter(fmt, max(1, min(len(jobs), os.cpu_count() or 1, 4))) as writer:
        for make, path in jobs:
            writer.submit(make, path)


__all__ = [
    "PARQUET_CODECS",
    "PARQUET_COMPRESSION",
    "ExportError",
    "Table",
    "TableWriter",
    "arrow_json_table",
    "block_table",
    "json_messages_table",
    "json_table",
    "write_table",
    "write_tables",
]
