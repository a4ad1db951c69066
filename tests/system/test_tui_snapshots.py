"""Snapshots of the main screens (pytest-textual-snapshot) at 100 and 160 columns: the trial picker, the live
view, the FAULT banner and the finished screen.

The data come from the scripted runner of tests/unit/tui_fakes.py, so every run draws the same screen;
the real runner and rig are exercised in test_tui_pilot.py. Update after a deliberate change of the
look with ``pytest tests/system/test_tui_snapshots.py --snapshot-update`` and review the SVGs.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

import hal
from tests.system.tui_helpers import until
from tests.unit.tui_fakes import (
    FakeConnection,
    FakeTrial,
    FrameResult,
    Log,
    Mark,
    Stats,
    StepStarted,
    fake_plan,
    sample,
)
from tui.app import SoftHandApp
from tui.model import LiveModel
from tui.trials import load_entry

ROOT = Path(__file__).resolve().parents[2]
#: the narrowest terminal the layout is made for, and a wide one
SIZES = pytest.mark.parametrize("size", [(100, 40), (160, 44)], ids=["100cols", "160cols"])


def broken(path: Path) -> FakeTrial:
    raise ValueError(f"{path}:12: step 3 (set): F1 = 400 kPa is above p_max_kpa 150 of the rig")


def scan(folder: Path, rig_config) -> list:
    grasp = FakeTrial("power grasp", "object: bottle, 50 mm\nclose all fingers, hold, release", [1] * 7)
    return [
        load_entry(Path("trials/power_grasp.toml"), rig_config, load=lambda p: grasp, plan=fake_plan),
        load_entry(Path("trials/too_much.toml"), rig_config, load=broken, plan=fake_plan),
    ]


def make_app() -> tuple[SoftHandApp, FakeConnection]:
    config = hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")
    connection = FakeConnection()
    app = SoftHandApp(config, lambda: connection, Path("trials"), scan=scan)
    # the session clock advances 1.5 s a reading, so every run draws the same session times
    ticks = itertools.count()
    app.model = LiveModel(session_clock=lambda: 1.5 * next(ticks))
    return app, connection


STATS = {
    "cycle_rate_hz": 99.8,
    "cycles": 412,
    "late_cycles": 2,
    "within_1ms": 0.9951,
    "overruns": 0,
    "worst_gap_ms": 11.4,
    "link": {
        "state": "up",
        "transactions": 830,
        "retries": 1,
        "errors": {"timeout": 1},
        "latency_ms": {"p50": 0.8, "p99": 2.9},
    },
    "frames": 120,
    "reconstructed": 114,
    "dropped_frames": 3,
    "fps": 29.9,
}


async def run_a_trial(pilot, connection: FakeConnection) -> None:
    """Load and start the trial, then feed a second of events."""
    app = pilot.app
    await until(pilot, lambda: app.connection is not None and app.entries, what="connection and trials")
    await pilot.press("enter")
    await until(pilot, lambda: app.model.state == "ARMED", what="ARMED")
    await pilot.press("s")
    await until(pilot, lambda: app.model.state == "RUNNING", what="RUNNING")
    runner = connection.runner
    runner.emit(Mark(0.0, "grasp"))
    runner.emit(StepStarted(0.0, 1, "set", "set F1 120, F2 120, F3 120, F4 120 kPa over 2 s"))
    for i in range(21):
        runner.emit(sample(i * 0.05, i * 5.0, cycle=i * 5))
    runner.emit(FrameResult(1.0, 30, True, np.array([41.5, 40.2, 38.9, 35.0, 22.1, 18.4]), "", 24.0))
    runner.emit(FrameResult(1.03, 31, False, np.array([np.nan] * 6), "F6 tip not found in 2 views", 26.0))
    runner.emit(Stats(1.0, STATS))
    runner.emit(Log(1.0, "warning", "frame 17 dropped: reconstruction busy"))
    runner.t_s = 1.05  # what follows (an e-stop, the trial's end) happens at this trial time
    await until(pilot, lambda: app.model.stats and app.model.frames == 2, what="the events")
    app.clear_notifications()
    await pilot.pause(0.2)


@SIZES
def test_picker_snapshot(snap_compare, size) -> None:
    app, _ = make_app()

    async def ready(pilot) -> None:
        await until(pilot, lambda: app.connection is not None and app.entries, what="the picker")
        app.clear_notifications()
        await pilot.pause(0.2)

    assert snap_compare(app, terminal_size=size, run_before=ready)


@SIZES
def test_picker_shows_a_broken_trial_in_place_snapshot(snap_compare, size) -> None:
    app, _ = make_app()

    async def ready(pilot) -> None:
        await until(pilot, lambda: app.connection is not None and app.entries, what="the picker")
        await pilot.press("down", "enter")  # enter on a broken trial: refused, with a notification
        await pilot.pause(0.2)

    assert snap_compare(app, terminal_size=size, run_before=ready)


@SIZES
def test_live_view_running_snapshot(snap_compare, size) -> None:
    app, connection = make_app()

    async def ready(pilot) -> None:
        await run_a_trial(pilot, connection)

    assert snap_compare(app, terminal_size=size, run_before=ready)


@SIZES
def test_fault_banner_snapshot(snap_compare, size) -> None:
    app, connection = make_app()

    async def ready(pilot) -> None:
        await run_a_trial(pilot, connection)
        await pilot.press("space")
        await until(pilot, lambda: app.model.state == "FAULT", what="FAULT")
        app.clear_notifications()
        await pilot.pause(0.2)

    assert snap_compare(app, terminal_size=size, run_before=ready)


@SIZES
def test_finished_screen_snapshot(snap_compare, size) -> None:
    app, connection = make_app()

    async def ready(pilot) -> None:
        await run_a_trial(pilot, connection)
        connection.runner.finish(Path("runs/20261217-061500-power-grasp"))
        await until(pilot, lambda: app.model.state == "DONE", what="DONE")
        app.clear_notifications()
        await pilot.pause(0.2)

    assert snap_compare(app, terminal_size=size, run_before=ready)


@SIZES
def test_live_view_angle_control_snapshot(snap_compare, size) -> None:
    """Two fingers under angle control: each target beside its reconstructed θ."""
    app, connection = make_app()

    async def run_before(pilot) -> None:
        await run_a_trial(pilot, connection)
        runner = connection.runner
        runner.emit(StepStarted(1.0, 2, "angle", "angle F2 40°, F3 30° over 0.5 s"))
        targets = np.array([np.nan, 40.0, 30.0, np.nan, np.nan, np.nan])
        base = sample(1.05, 60.0, cycle=105)
        runner.emit(dataclasses.replace(base, angle_targets_deg=targets))
        runner.emit(FrameResult(1.1, 33, True, np.array([41.5, 39.6, 30.4, 35.0, 22.1, 18.4]), "", 25.0))
        await until(pilot, lambda: np.isfinite(app.model.angle_targets_deg).any(), what="the targets")
        await pilot.pause(0.2)

    assert snap_compare(app, terminal_size=size, run_before=run_before)
