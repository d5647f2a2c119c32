"""Line numbers for TOML keys, so validation errors can name file, line and field.

tomllib reports no positions; a light scan maps (table, [index,] key) paths to
the line where they are set. Used by every TOML loader of the project.
"""

from __future__ import annotations

import re
from typing import Any

_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-]+)\s*\]\]?")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


def line_index(text: str) -> dict[tuple[Any, ...], int]:
    """Map (table, [index,] key) paths to 1-based line numbers; array tables count from 1."""
    index: dict[tuple[Any, ...], int] = {}
    counts: dict[str, int] = {}
    table: tuple[Any, ...] = ()
    for n, line in enumerate(text.splitlines(), start=1):
        m = _HEADER.match(line)
        if m:
            name = m.group(2)
            if m.group(1) == "[[":
                counts[name] = counts.get(name, 0) + 1
                table = (name, counts[name])
            else:
                table = (name,)
            index.setdefault(table, n)
            continue
        k = _KEY.match(line)
        if k:
            index.setdefault((*table, k.group(1)), n)
    return index


def field_name(path: tuple[Any, ...]) -> str:
    """("units", 2, "length_mm") -> "units[2].length_mm"."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "<file>"
