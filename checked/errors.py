"""What a check finds: one :class:`Problem` per fault, gathered in one :class:`FileProblems`."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Problem:
    """One fault in a file: ``file`` as the user named it, ``line`` (1-based, None when unknown), ``key``
    the dotted path of the key (``views.top.flip``; array entries 1-based as ``steps[2]``), ``message``
    what is wrong and what to do; ``at`` the key path as a tuple."""

    file: str
    line: int | None
    key: str
    message: str
    at: tuple[str | int, ...] = field(default=(), compare=False)  # the key path as a tuple (0-based)

    def __str__(self) -> str:
        """``FILE:LINE: key: message``; a problem of the whole file (no key) reads ``FILE: message``, its
        message says where (tomllib's syntax errors name line and column themselves)."""
        if not self.key:
            return f"{self.file}: {self.message}"
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        return f"{where}: {self.key}: {self.message}"


class FileProblems(ValueError):
    """Every problem found in one file, in file order. Its text is one line (the CLI prints it as one),
    the problems joined by ``; ``. ``exit_code = 2``: bad input, printed without a traceback."""

    exit_code = 2

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = sorted(problems, key=lambda p: (p.line is None, p.line or 0))
        super().__init__("; ".join(str(p) for p in self.problems))
