"""The command line's progress displays: a bar on a terminal that names the step a job is in, nothing at
all when stderr is not a terminal; the analysis names its steps in order."""

from __future__ import annotations

import io

from rich.console import Console

from analysis.pipeline import STEPS, analyze_run
from sim.synthetic_run import write_synthetic_run
from softhand.progress import frame_progress, named_steps


def _console(terminal: bool) -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, force_terminal=terminal, width=100), out


def test_named_steps_show_each_step_on_a_terminal_and_nothing_elsewhere() -> None:
    console, out = _console(terminal=True)
    with named_steps(("reading", "drawing"), console) as begin:
        begin("reading")
        begin("drawing")
    text = out.getvalue()
    assert "drawing" in text and "2/2" in text, text
    console, out = _console(terminal=False)
    with named_steps(("reading", "drawing"), console) as begin:
        begin("reading")
    assert out.getvalue() == "", "a log file gets no progress lines"


def test_the_analysis_names_its_steps_in_order(tmp_path) -> None:
    run = write_synthetic_run(tmp_path / "run", seed=1)
    seen: list[str] = []
    analyze_run(run, on_step=seen.append, plots=False)  # the steps, not the figures (drawn elsewhere)
    assert seen == list(STEPS)


def test_frame_progress_shows_frames_their_rate_and_the_time_left() -> None:
    clock = iter(float(t) for t in range(100))
    console, out = _console(terminal=True)
    with frame_progress(console) as progress:
        progress.get_time = lambda: next(clock)  # one second per update: the rate is exact
        task = progress.add_task("reconstruct 0/4 chunks", total=400)
        for done in (100, 200, 300):
            progress.update(task, completed=done, description=f"reconstruct {done // 100}/4 chunks")
        progress.refresh()
    text = out.getvalue()
    assert "reconstruct 3/4 chunks" in text and "300/400" in text, text
    assert "100.0 frames/s" in text, text
    assert "ETA" in text and "0:00:01" in text, text
