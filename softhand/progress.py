"""Progress bars of the command line's long jobs (rich.progress), on the terminal only.

Written to stderr, so a command's own output (``--json``, tables) stays clean; disabled when stderr is
not a terminal, so a log file gets no progress lines at all.
"""

from __future__ import annotations

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


def _terminal() -> Console:
    return Console(stderr=True)


def step_progress(console: Console | None = None) -> Progress:
    """A progress display for a few named steps: ``{task.description}``, bar, n/total, elapsed."""
    console = console or _terminal()
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=not console.is_terminal,
    )


def frame_progress(console: Console | None = None, quiet: bool = False) -> Progress:
    """A progress display for work counted in frames: description, bar, n/total, %, elapsed, ETA."""
    console = console or _terminal()
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=False,
    )
