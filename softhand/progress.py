"""Progress bars of the command line's long jobs (rich.progress), on the terminal only.

Written to stderr, so a command's own output (``--json``, tables) stays clean; disabled when stderr is
not a terminal, so a log file gets no progress lines at all.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


class RateColumn(ProgressColumn):
    """The work's rate, ``{n} {unit}/s``, over rich's estimate window (the last 30 s); a dash before the
    first two updates."""

    def __init__(self, unit: str = "frames") -> None:
        super().__init__()
        self.unit = unit

    def render(self, task: Task) -> Text:
        speed = task.speed
        return Text(f"{speed:.1f} {self.unit}/s" if speed is not None else f"– {self.unit}/s")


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
    """A progress display for work counted in frames: description, bar, n/total, %, frames/s, elapsed, ETA."""
    console = console or _terminal()
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        RateColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=False,
    )


@contextmanager
def named_steps(names: Sequence[str], console: Console | None = None) -> Iterator[Callable[[str], None]]:
    """A bar over the steps ``names`` of a job that says which step it is in: yields the callback the job
    calls with each step's name as the step begins (a name not in ``names`` is shown, not counted)."""
    with step_progress(console) as progress:
        bar = progress.add_task(names[0] if names else "", total=len(names))
        begun: list[str] = []

        def begin(name: str) -> None:
            if name in names and name not in begun:
                begun.append(name)
            # drawn now: a step lasts seconds, the next timed redraw may come after it began the next
            progress.update(bar, completed=max(len(begun) - 1, 0), description=name, refresh=True)

        yield begin
        progress.update(bar, completed=len(begun), description="done")
