"""``softhand tui --sim`` in a real terminal (tmux): keys in, screen text out, a clean exit.

The TUI starts the simulated rig in its own process; the test picks a trial, starts it, e-stops, clears,
quits, and checks the exit code and the run folder the trial left behind.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from tests.system.tmux import TMUX, TmuxTerminal
from tests.system.tui_helpers import write_trials

ROOT = Path(__file__).resolve().parents[2]
# the TUI runs --no-vision here (no camera, no reconstruction to starve) and the loop and the simulator
# keep their own real-time schedule: these run beside the rest of the suite
pytestmark = pytest.mark.skipif(TMUX is None, reason="tmux is not installed (.ci/run installs it)")


#: A trial of about 2.5 s: F1 to 40 kPa, a hold, back to 0.
QUICK_TRIAL = """\
[trial]
name = "quick grasp"

[[steps]]
kind = "set"
pressures_kpa = { F1 = 40 }
ramp_s = 0.5

[[steps]]
kind = "hold"
duration_s = 1.5

[[steps]]
kind = "set"
pressures_kpa = { F1 = 0 }
ramp_s = 0.5
"""


class Terminal(TmuxTerminal):
    """The TUI's terminal: session ``tui``."""

    def __init__(self, command: str, width: int = 150, height: int = 45) -> None:
        super().__init__(command, "tui", width, height)


@pytest.mark.timeout(90)
def test_softhand_tui_sim_in_tmux(tmp_path: Path) -> None:
    trials = write_trials(tmp_path / "trials")
    runs = tmp_path / "runs"
    code_file = tmp_path / "exit_code"
    softhand = Path(sys.executable).with_name("softhand")
    command = (
        f"cd {ROOT} && env -u COLUMNS -u LINES TERM=xterm-256color {softhand} tui --sim --no-vision --trials {trials} --out {runs}; "
        f"echo $? > {code_file}; sleep 30"
    )
    term = Terminal(command)
    try:
        term.wait_for("a_short_grasp.toml", 30.0)  # the picker lists the trials ...
        term.wait_for("✗ b_too_much.toml")  # ... marks the broken one ...
        term.wait_for("space E-STOP")  # ... and the footer shows the e-stop key
        term.wait_for("pick a trial (t)", 20.0)  # connected: the banner says IDLE and what to do
        term.keys("Enter")
        term.wait_for("press s to start")
        term.keys("s")
        screen = term.wait_for("RUNNING")
        term.wait_for("cycle rate")
        assert "F1" in screen and "P3" in screen
        term.keys("Space")
        screen = term.wait_for("E-STOP / FAULT")
        assert "operator e-stop" in screen
        term.keys("c")
        term.wait_for("fault cleared")
        term.keys("q")
        deadline = time.monotonic() + 20
        while not code_file.exists():
            assert time.monotonic() < deadline, f"softhand tui did not exit; the screen:\n{term.screen()}"
            time.sleep(0.1)
        assert code_file.read_text().strip() == "0"
    finally:
        term.close()
    run_dirs = [p for p in runs.iterdir() if p.is_dir()]
    assert len(run_dirs) == 1, "the started trial left one run folder"
    assert (run_dirs[0] / "events.csv").is_file()
    assert "operator e-stop" in (run_dirs[0] / "events.csv").read_text()


@pytest.mark.timeout(90)
def test_the_finished_screen_says_where_the_run_went(tmp_path: Path) -> None:
    """At 100 columns: a trial runs to its end, the banner names its run folder, every key stays listed."""
    trials = tmp_path / "trials"
    trials.mkdir()
    (trials / "a_quick_grasp.toml").write_text(QUICK_TRIAL)  # its end is what this test is about
    runs = tmp_path / "runs"
    softhand = Path(sys.executable).with_name("softhand")
    command = (
        f"cd {ROOT} && env -u COLUMNS -u LINES TERM=xterm-256color {softhand} tui --sim --no-vision --trials {trials} --out {runs}; "
        "sleep 30"
    )
    term = Terminal(command, width=100, height=40)
    try:
        term.wait_for("pick a trial (t)", 30.0)
        term.keys("Enter")
        term.wait_for("press s to start")
        term.keys("s")
        screen = term.wait_for("run saved in", 30.0)
        assert "DONE" in screen
        run_dirs = [p for p in runs.iterdir() if p.is_dir()]
        assert len(run_dirs) == 1
        # the banner may fold a long path over its width: compare without the line breaks
        assert run_dirs[0].name in screen.replace("\n", "").replace("┃", "").replace(" ", "")
        assert "q Quit" in screen and "t Trials" in screen, "the footer keeps every key at 100 columns"
        term.keys("s")
        term.wait_for("the trial has ended")
        term.keys("q")
    finally:
        term.close()
