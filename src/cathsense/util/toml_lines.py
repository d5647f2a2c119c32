"""Line numbers for TOML keys, so validation errors can name file, line and field.

tomllib reports no positions; a light scan maps (table, [index,] key) paths to
the line where they are set. Used by every TOML loader of the project, most through
:class:`TomlContext` (parse, locate, fail, and the number/integer/string/table checks).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Collection, Iterable, Mapping
from pathlib import Path
from typing import Any, Generic, TypeVar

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
        if p == "":  # a top-level key written as ("", key)
            continue
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "<file>"


# --- validation context shared by the TOML loaders ----------------------------------------

E = TypeVar("E", bound=Exception)
Check = Callable[[float], str | None]


def positive(v: float) -> str | None:
    """A :data:`Check`: None if ``v > 0``, else the problem."""
    return None if v > 0 else f"must be > 0 (got {v})"


def non_negative(v: float) -> str | None:
    """A :data:`Check`: None if ``v >= 0``, else the problem."""
    return None if v >= 0 else f"must be >= 0 (got {v})"


def fraction(v: float) -> str | None:
    """A :data:`Check`: None if ``0 < v <= 1``, else the problem."""
    return None if 0 < v <= 1 else f"must lie in (0, 1] (got {v})"


def read_text(path: str | Path, error: type[E]) -> str:
    """The UTF-8 text of ``path``, or ``error("PATH: cannot read: ...")``."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read: {exc}") from None


class TomlContext(Generic[E]):
    """Parses one TOML text and builds ``error`` exceptions reading
    ``"source:line: field: message"`` for key paths such as ``("units", 2, "length_mm")``.

    ``lines`` replaces the :func:`line_index` of ``text`` (a loader with sub-tables the
    scan does not know files them itself). The coercion helpers raise the same errors.
    """

    def __init__(
        self,
        source: str,
        text: str,
        error: type[E],
        lines: dict[tuple[Any, ...], int] | None = None,
    ) -> None:
        self.source = source
        self.text = text
        self.error = error
        self.lines = line_index(text) if lines is None else lines

    def parse(self) -> dict[str, Any]:
        """The parsed text; a syntax error names the line tomllib reports."""
        try:
            return tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as exc:
            # tomllib (3.11) has no lineno attribute; its message ends "(at line L, column C)"
            at = re.search(r"at line (\d+)", str(exc))
            where = f"{self.source}:{at.group(1)}" if at else self.source
            raise self.error(f"{where}: invalid TOML: {exc}") from None

    def line(self, path: tuple[Any, ...]) -> int | None:
        """The line of ``path``, else of its nearest enclosing table that has one."""
        for cut in range(len(path), 0, -1):
            line = self.lines.get(path[:cut])
            if line is not None:
                return line
        return None

    def fail(self, path: tuple[Any, ...], message: str) -> E:
        """The error for ``path`` (raise it): ``source:line: field: message``."""
        line = self.line(path)
        where = f"{self.source}:{line}" if line is not None else self.source
        return self.error(f"{where}: {field_name(path)}: {message}")

    def number(self, path: tuple[Any, ...], value: Any, check: Check | None = None) -> float:
        """``value`` as a finite float (not a bool) that passes ``check``."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, f"expected a number, got {type(value).__name__} {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(path, f"must be finite (got {x})")
        if check is not None and (problem := check(x)):
            raise self.fail(path, problem)
        return x

    def integer(self, path: tuple[Any, ...], value: Any, minimum: int | None = None) -> int:
        """``value`` as an int (not a bool), at least ``minimum`` if given."""
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, f"expected an integer, got {type(value).__name__} {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(path, f"must be >= {minimum} (got {value})")
        return value

    def string(self, path: tuple[Any, ...], value: Any, strip: bool = False) -> str:
        """``value`` as a non-empty str (with ``strip``, not only white space either)."""
        if not isinstance(value, str) or not (value.strip() if strip else value):
            raise self.fail(path, f"expected a non-empty string, got {value!r}")
        return value

    def table(self, path: tuple[Any, ...], value: Any, allowed: Collection[str]) -> dict[str, Any]:
        """``value`` as a table whose keys are all ``allowed`` (listed in the message in
        their order, sorted if ``allowed`` is a set)."""
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a table, got {type(value).__name__}")
        for key in value:
            if key not in allowed:
                names = sorted(allowed) if isinstance(allowed, set | frozenset) else allowed
                raise self.fail((*path, key), f"unknown key (allowed: {', '.join(names)})")
        return value

    def require(self, path: tuple[Any, ...], table: Mapping[str, Any], keys: Iterable[str]) -> None:
        """Fail at ``path`` naming the first of ``keys`` missing from ``table``."""
        for key in keys:
            if key not in table:
                raise self.fail(path, f"missing field '{key}'")
