"""Where each key of a TOML file sits: tomllib gives no positions, so a small scan of the text finds them.

Chosen over ``tomlkit`` (which keeps positions only as offsets inside its own document tree, and would be a
second parser whose view of the file could differ from tomllib's): the scan only has to map a key path to
a line, and where it cannot tell (a key inside a multi-line array) the caller falls back to the nearest
enclosing key or table header, which is still the right place to look.
"""

from __future__ import annotations

import re

Path = tuple[str | int, ...]

_BARE = r'[A-Za-z0-9_-]+|"[^"]*"|\'[^\']*\''
_DOTTED = rf"(?:{_BARE})(?:\s*\.\s*(?:{_BARE}))*"
_AOT = re.compile(rf"^\s*\[\[\s*({_DOTTED})\s*\]\]")
_TABLE = re.compile(rf"^\s*\[\s*({_DOTTED})\s*\]")
_KEY = re.compile(rf"^\s*({_DOTTED})\s*=")
_INNER = re.compile(rf"[{{,]\s*({_DOTTED})\s*=")


def _parts(dotted_key: str) -> list[str]:
    return [p.strip().strip("\"'") for p in re.findall(rf"{_BARE}", dotted_key)]


def code_of(raw: str) -> str:
    """The line without its comment and the text of its strings (so brackets in strings do not count)."""
    out = re.sub(r'"(?:[^"\\]|\\.)*"|\'[^\']*\'', lambda m: '"' + "_" * (len(m.group()) - 2) + '"', raw)
    return out.split("#", 1)[0]


class _Scan:
    def __init__(self) -> None:
        self.lines: dict[Path, int] = {}
        self.arrays: dict[Path, int] = {}  # array of tables -> entries so far
        self.table: Path = ()

    def resolve(self, parts: list[str]) -> Path:
        out: Path = ()
        for p in parts:
            out = (*out, p)
            if out in self.arrays:
                out = (*out, self.arrays[out] - 1)
        return out

    def header(self, parts: list[str], n: int, array: bool) -> None:
        if array:
            base = (*self.resolve(parts[:-1]), parts[-1])
            self.arrays[base] = self.arrays.get(base, 0) + 1
            self.table = (*base, self.arrays[base] - 1)
            self.lines.setdefault(base, n)
        else:
            self.table = self.resolve(parts)
        self.lines.setdefault(self.table, n)

    def key(self, parts: list[str], code: str, n: int) -> None:
        full = (*self.table, *parts)
        for k in range(len(self.table) + 1, len(full) + 1):
            self.lines.setdefault(full[:k], n)
        value = code.split("=", 1)[1]
        if value.lstrip().startswith("{"):
            # an inline table: its keys (first level) are on this line
            for m in _INNER.finditer(value):
                self.lines.setdefault((*full, *_parts(m.group(1))), n)


def key_lines(text: str) -> dict[Path, int]:
    """Line (1-based) of each key and table of a TOML text, by path (``("steps", 1, "duration_s")``, the
    second ``[[steps]]`` entry's ``duration_s``). Keys inside multi-line arrays and strings are skipped."""
    scan = _Scan()
    depth = 0  # open brackets and braces carried over from earlier lines
    multiline = False
    for n, raw in enumerate(text.splitlines(), start=1):
        if raw.count('"""') % 2 or raw.count("'''") % 2:
            multiline = not multiline
            continue
        if multiline:
            continue
        code = code_of(raw)
        if depth == 0:
            m = _AOT.match(code)
            if m:
                scan.header(_parts(m.group(1)), n, array=True)
                continue
            m = _TABLE.match(code)
            if m:
                scan.header(_parts(m.group(1)), n, array=False)
                continue
            m = _KEY.match(code)
            if m:
                scan.key(_parts(m.group(1)), code, n)
        depth = max(0, depth + code.count("[") + code.count("{") - code.count("]") - code.count("}"))
    return scan.lines


def line_of(lines: dict[Path, int], path: Path) -> int | None:
    """The line of ``path``, or of its nearest enclosing key or table that has one."""
    for k in range(len(path), 0, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return None


def dotted(path: Path) -> str:
    """``steps[2].pressures_kpa.F1`` for ``("steps", 1, "pressures_kpa", "F1")``: entries 1-based, as a
    reader counts them in the file."""
    out = ""
    for part in path:
        out += f"[{part + 1}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out
