"""The one TOML reader and the one JSON(-lines) reader, both with a nesting limit.

Python's ``tomllib`` and ``json`` parse nested tables, inline tables and arrays by recursion: 400
levels of ``a = {b = {c = ...}}`` in a state.toml or ``[[[[...]]]]`` in a journal line raise
``RecursionError``, which no reader caught (the server did not start). Every structured text file
radarviz reads goes through here instead: session.toml, state.toml, configs, ROS mapping files
(:func:`read_toml` / :func:`loads_toml`) and the label journal, metrics.jsonl and the jobs' progress
lines (:func:`loads_json` / :func:`json_lines`).

Nesting is counted before the parser runs (brackets and braces outside strings and comments), and the
parsed value is walked once more (dotted keys and ``[a.b.c]`` headers nest without brackets). Anything
deeper than :data:`MAX_DEPTH` levels is a DataError naming the file (and line): no file radarviz
writes nests more than 4 levels. ``RecursionError`` from a parser is still caught, as a last guard.
"""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.errors import DataError

__all__ = ["MAX_DEPTH", "read_toml", "loads_toml", "loads_json", "json_lines", "JsonLine", "nesting_depth"]

#: Deepest nesting of tables / arrays / objects any reader accepts (radarviz's own files use at most 4).
MAX_DEPTH = 32

_JSON_SKIP = re.compile(r'"(?:[^"\\]|\\.)*"?', re.S)  # strings (an unterminated one runs to the end)
_TOML_SKIP = re.compile(r"'''.*?(?:'''|\Z)|\"\"\"(?:[^\\]|\\.)*?(?:\"\"\"|\Z)|\"(?:[^\"\\\n]|\\.)*\"?|'[^'\n]*'?|#[^\n]*",
                        re.S)
_BRACKET = re.compile(r"[\[\]{}]")


def nesting_depth(text: str, toml: bool = False) -> int:
    """Deepest bracket / brace nesting of ``text`` outside strings (and, for TOML, comments)."""
    if text.count("[") + text.count("{") <= MAX_DEPTH:  # cannot be deeper: skip the scan
        return 0
    bare = (_TOML_SKIP if toml else _JSON_SKIP).sub(" ", text)
    depth = deepest = 0
    for m in _BRACKET.finditer(bare):
        if m.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
        else:
            depth = max(0, depth - 1)
    return deepest


def _value_depth(value: Any) -> int:
    """Nesting of a parsed value (dicts and lists), walked without recursion."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            children: Any = v.values()
        elif isinstance(v, list):
            children = v
        else:
            continue
        deepest = max(deepest, d + 1)
        if d + 1 > MAX_DEPTH:
            return d + 1
        stack.extend((c, d + 1) for c in children)
    return deepest


def _too_deep(where: str | Path | None, line: int | None = None) -> DataError:
    at = f"line {line}: " if line else ""
    return DataError(f"{at}nested more than {MAX_DEPTH} levels deep (tables, arrays or objects); refused",
                     path=where)


def loads_toml(text: str, where: str | Path | None = None, what: str = "") -> dict[str, Any]:
    """Parse TOML text; malformed or too deep -> DataError naming ``where`` (``what``: the file's role)."""
    label = f"{what} " if what else ""
    if nesting_depth(text, toml=True) > MAX_DEPTH:
        raise _too_deep(where)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise DataError(f"{label}is not valid TOML: {e}" if what else f"not valid TOML: {e}", path=where) from None
    except RecursionError:
        raise _too_deep(where) from None
    if _value_depth(doc) > MAX_DEPTH:
        raise _too_deep(where)
    return doc


def read_toml(path: str | Path, what: str = "") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable, malformed or too deeply nested file raises DataError
    naming it. ``what`` names the file's role in the messages ("mapping" -> "mapping is not valid TOML: ...")."""
    path = Path(path)
    label = f"{what} " if what else ""
    try:
        text = path.read_text()
    except FileNotFoundError as e:
        raise DataError(f"{label}file not found", path=path) from e
    except OSError as e:
        raise DataError(f"cannot read {label or 'file '}({e.strerror})", path=path) from e
    except UnicodeDecodeError as e:
        raise DataError(f"{label}is not valid TOML: {e}" if what else f"not valid TOML: {e}", path=path) from e
    return loads_toml(text, path, what)


def loads_json(text: str | bytes, where: str | Path | None = None, line: int | None = None) -> Any:
    """Parse one JSON document (a journal line, a progress line); not JSON, not UTF-8 or nested more
    than MAX_DEPTH -> DataError naming ``where`` (and ``line``). NaN / Infinity are accepted as
    Python's json does: callers check finiteness where it matters."""
    at = f"line {line}: " if line else ""
    try:
        s = text.decode("utf-8") if isinstance(text, bytes) else text
    except UnicodeDecodeError as e:
        raise DataError(f"{at}not valid JSON (not UTF-8: {e.reason})", path=where) from None
    if nesting_depth(s) > MAX_DEPTH:
        raise _too_deep(where, line)
    try:
        return json.loads(s)
    except json.JSONDecodeError as e:
        raise DataError(f"{at}not valid JSON ({e.msg} at column {e.colno})", path=where) from None
    except RecursionError:
        raise _too_deep(where, line) from None


@dataclass(frozen=True)
class JsonLine:
    """One line of a JSON-lines file: its number (from 1), the value or the DataError that refused it,
    and whether it is the last line cut off before its newline (a write that was torn)."""

    number: int
    value: Any = None
    error: DataError | None = None
    torn: bool = False


def json_lines(raw: bytes, where: str | Path | None = None) -> Iterator[JsonLine]:
    """Every non-blank line of a JSON-lines file's bytes, parsed by :func:`loads_json`. A bad line is
    yielded with its error (the caller reports and skips it); nothing is raised."""
    lines = raw.split(b"\n")
    torn_tail = raw != b"" and not raw.endswith(b"\n")
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        torn = torn_tail and n == len(lines)
        try:
            yield JsonLine(n, loads_json(line, where, n), torn=torn)
        except DataError as e:
            yield JsonLine(n, error=e, torn=torn)
