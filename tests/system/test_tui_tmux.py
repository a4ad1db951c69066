"""``softhand tui --sim`` in a real terminal (tmux): keys in, screen text out, a clean exit.

The TUI starts the simulated rig in its own process; the test picks a trial, starts it, e-stops, clears,
quits, and checks the exit code and the run folder the trial left behind.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tests.system.tui_helpers import write_trials

ROOT = Path(__file__).resolve().parents[2]
TMUX = shutil.which("tmux")
pytestmark = pytest.mark.skipif(TMUX is None, reason="tmux is not installed (.ci/run installs it)")


class Terminal:
    """One tmux server of our own (``-L``), one window of ``width`` × ``height`` running ``command``."""

    def __init__(self, command: str, width: int = 150, height: int = 45) -> None:
        self.socket = f"softhand-test-{uuid.uuid4().hex[:8]}"
        self.tmux([
            "new-session", "-d", "-s", "tui", "-x", str(width), "-y", str(height), command
        ])  # fmt: skip

    def tmux(self, args: list[str]) -> str:
        out = subprocess.run(
            [TMUX, "-L", self.socket, "-f", "/dev/null", *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        return out.stdout

    def screen(self) -> str:
        return self.tmux(["capture-pane", "-p", "-t", "tui"])

    def keys(self, *keys: str) -> None:
        self.tmux(["send-keys", "-t", "tui", *keys])

    def wait_for(self, text: str, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            screen = self.screen()
            if text in screen:
                return screen
            if time.monotonic() > deadline:
                raise AssertionError(f"{text!r} did not appear within {timeout_s:g} s; the screen:\n{screen}")
            time.sleep(0.1)  # polling the terminal, with a deadline

    def close(self) -> None:
        self.tmux(["kill-server"])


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
    trials = write_trials(tmp_path / "trials")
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
