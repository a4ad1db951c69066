"""Shared pieces of the TUI system tests: a short trial, a poll-with-deadline for pilots, screen text."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from textual.pilot import Pilot

#: A short grasp: F1..F4 up to 80 kPa, several short holds (so a pause lands at a step boundary quickly),
#: then back to 0. About 13 s, so a slow machine still finds it running.
SHORT_TRIAL = (
    """\
[trial]
name = "short grasp"
object = "test cylinder"

[[steps]]
kind = "mark"
name = "grasp"

[[steps]]
kind = "set"
pressures_kpa = { F1 = 80, F2 = 80, F3 = 80, F4 = 80, P1 = 20 }
ramp_s = 0.6
"""
    + "".join('\n[[steps]]\nkind = "hold"\nduration_s = 0.4\n' for _ in range(30))
    + """
[[steps]]
kind = "mark"
name = "release"

[[steps]]
kind = "set"
pressures_kpa = { F1 = 0, F2 = 0, F3 = 0, F4 = 0, P1 = 0 }
ramp_s = 0.5
"""
)

#: A grasp that holds for a minute: for tests that must find a trial still running.
LONG_TRIAL = """\
[trial]
name = "long hold"

[[steps]]
kind = "set"
pressures_kpa = { F1 = 60, F2 = 60 }
ramp_s = 0.5

[[steps]]
kind = "hold"
duration_s = 60.0
"""

#: A trial that would leave F1's limits (p_max 150 kPa on the simulated rig): shown with its error.
BROKEN_TRIAL = """\
[trial]
name = "too much"

[[steps]]
kind = "set"
pressures_kpa = { F1 = 400 }
ramp_s = 1.0
"""


#: The runner's loop watchdog for these tests, s. The machine is shared: a busy moment can stall a thread
#: for a few hundred ms, which is not what a TUI test is about.
LOOP_WATCHDOG_S = 2.0


def tolerant(config: Any) -> Any:
    """``config`` with the device watchdog above :data:`LOOP_WATCHDOG_S`, so a stall that the runner
    tolerates cannot trip the device behind its back (the safety tests of hal/controller test both)."""
    return dataclasses.replace(config, watchdog=dataclasses.replace(config.watchdog, timeout_ms=3000))


def write_trials(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "a_short_grasp.toml").write_text(SHORT_TRIAL)
    (folder / "b_too_much.toml").write_text(BROKEN_TRIAL)
    (folder / "c_long_hold.toml").write_text(LONG_TRIAL)
    return folder


async def until(pilot: Pilot, condition: Callable[[], bool], timeout_s: float = 10.0, what: str = "") -> None:
    """Let the app run until ``condition()`` holds; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            notes = [n.message for n in pilot.app._notifications]  # what the operator was told
            raise AssertionError(
                f"timed out after {timeout_s:g} s waiting for {what or condition}; notifications: {notes}"
            )
        await pilot.pause(0.05)


def screen_text(app) -> str:
    """The current screen as plain text, one line per terminal row."""
    return "\n".join(strip.text for strip in app.screen._compositor.render_strips())
