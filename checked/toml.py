"""TOML syntax, with the nesting bounded: tomllib recurses on nested arrays and inline tables."""

from __future__ import annotations

import re
import tomllib
from typing import Any

from checked.errors import FileProblems, Problem
from checked.lines import code_of, dotted, key_lines, line_of

#: Deeper than any file of ours needs (a trial's repeats nest two levels of tables per level).
MAX_DEPTH = 48


def parse_toml(text: str, file: str) -> dict[str, Any]:
    """The TOML document in ``text``; raises :class:`FileProblems` naming the line of a syntax error, or
    the first key nested deeper than :data:`MAX_DEPTH` tables and arrays."""
    line = _deep_line(text)
    if line is not None:
        # refused before parsing: tomllib recurses on nested values and slows down on long dotted headers
        raise FileProblems(
            [Problem(file, line, "", f"nests more than {MAX_DEPTH} levels deep (line {line}); flatten it")]
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # Python 3.11's TOMLDecodeError carries the position only in its text
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        raise FileProblems(
            [Problem(file, int(m.group(1)) if m else None, "", f"not valid TOML: {exc}")]
        ) from None
    except RecursionError:
        raise FileProblems(
            [Problem(file, None, "", f"arrays or tables nested too deeply (at most {MAX_DEPTH})")]
        ) from None
    deep = _too_deep(data)
    if deep is not None:
        line = line_of(key_lines(text), deep)
        raise FileProblems(
            [Problem(file, line, dotted(deep), f"nested more than {MAX_DEPTH} levels deep; flatten it", deep)]
        )
    return data


def _deep_line(text: str) -> int | None:
    """The first line whose table header, dotted key or open brackets and braces nest more than
    MAX_DEPTH levels (a scan of the text, linear in its length), or None."""
    depth = 0
    for n, raw in enumerate(text.splitlines(), start=1):
        code = code_of(raw)
        head = code.lstrip()
        if depth == 0 and head.startswith("["):
            if head.split("]", 1)[0].count(".") >= MAX_DEPTH:
                return n
            continue
        if depth == 0 and code.split("=", 1)[0].count(".") >= MAX_DEPTH:
            return n
        for ch in code:
            depth += (ch in "[{") - (ch in "]}")
            if depth > MAX_DEPTH:
                return n
        depth = max(depth, 0)
    return None


def _too_deep(data: Any) -> tuple[str | int, ...] | None:
    """The path of the first value nested deeper than MAX_DEPTH (walked without recursion), or None."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(data, ())]
    while stack:
        node, path = stack.pop()
        if len(path) > MAX_DEPTH:
            return path
        if isinstance(node, dict):
            stack.extend((v, (*path, k)) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, (*path, i)) for i, v in enumerate(node))
    return None
