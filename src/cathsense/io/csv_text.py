"""Float columns as CSV text, each distinct value and each repeated column formatted once.

Arrow's CSV writer formats every float it writes (~90 ns a value): most of a CSV
export's time. Two things repeat in a recording's tables: values (held motor positions,
torques and tensions quantised by the drives) and whole columns (``t_s`` of every 1 kHz
table, the motor state in ``estimator_input``). :func:`csv_ready` turns float columns
into strings with Arrow's own float-to-text cast (the CSV writer's formatting, so the
bytes are the same): a column of few distinct values through its dictionary (each
value formatted once), a column already formatted for another table of the same export
taken from the :class:`TextCache` (found by a cheap fingerprint, confirmed equal).
"""

from __future__ import annotations

import threading
from concurrent.futures import Future
from typing import Any

import numpy as np

_SAMPLE = 1000  # values looked at to guess a column's distinct count
_FEW = 8  # "few distinct": at most 1/_FEW of the values


class TextCache:
    """Float columns already turned into text in one export (thread-safe: a column
    another thread is formatting is waited for, not formatted twice)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._entries: dict[tuple[float, ...], list[tuple[np.ndarray, Future[Any]]]] = {}

    def text(self, values: np.ndarray, column: Any) -> Any:
        """The text of ``column`` (a float ``pyarrow`` array; ``values`` its (n,) numpy
        view, NaN where null)."""
        n = len(values)
        key = (float(n), *(float(values[i]) for i in (0, n // 2, n - 1)))
        with self._lock:
            same = self._entries.setdefault(key, [])
            found = next(
                (f for v, f in same if v is values or np.array_equal(v, values, equal_nan=True)),
                None,
            )
            if found is None:
                mine: Future[Any] = Future()
                same.append((values, mine))
        if found is not None:
            return found.result()
        try:
            mine.set_result(_format(column))
        except BaseException as exc:
            mine.set_exception(exc)
            raise
        return mine.result()


def _format(column: Any) -> Any:
    import pyarrow as pa
    import pyarrow.compute as pc

    if len(column) >= _SAMPLE:
        head = pc.count_distinct(column.slice(0, _SAMPLE)).as_py()
        if head * _FEW < _SAMPLE:
            d = pc.dictionary_encode(column)
            if len(d.dictionary) * _FEW < len(column):
                return pc.take(pc.cast(d.dictionary, pa.string()), d.indices)
    return pc.cast(column, pa.string())


def csv_ready(t: Any, cache: TextCache | None = None) -> tuple[Any, str]:
    """``t`` (a ``pyarrow.Table``) with its float columns as text, and the quoting style
    for Arrow's CSV writer: "none" (the text needs none), unless a string column holds a
    value that needs quotes (or an empty string, which unquoted would read as null):
    then ``t`` as it is and "needed"."""
    import pyarrow as pa
    import pyarrow.compute as pc

    text = [c for c in t.columns if pa.types.is_string(c.type) or pa.types.is_large_string(c.type)]
    if any(pc.any(pc.match_substring_regex(c, r'^$|[",\r\n]')).as_py() for c in text):
        return t, "needed"
    cache = TextCache() if cache is None else cache
    cols = []
    for c in t.columns:
        if pa.types.is_floating(c.type) and len(c):
            arr = c.combine_chunks() if isinstance(c, pa.ChunkedArray) else c
            values = arr.to_numpy(zero_copy_only=False)  # null → NaN
            c = cache.text(values, arr)
        cols.append(c)
    return pa.table(cols, names=t.column_names), "none"


__all__ = ["TextCache", "csv_ready"]
