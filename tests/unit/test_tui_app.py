"""The app through Textual's pilot, without sockets or processes.

E-stop from every screen (on the twin: the real runner vents it), and with the scripted runner of
tui_fakes: the manual dialog against each channel's limits, keys enabled by state, a rig that cannot be
opened, a fault that will not clear, quitting. The whole flow against `softhand sim` in another process is
tests/system/test_tui_pilot.py.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from textual.widgets import Select

import hal
from controller import TrialRunner
from kinematics.names import CHANNELS
from sim.twin import SimulatedRig
from tests.system.tui_helpers import LOOP_WATCHDOG_S, screen_text, tolerant, until, write_trials
from tests.unit.tui_fakes import FakeConnection
from tui.app import SoftHandApp
from tui.connection import RigConnection
from tui.screens.dialogs import ConfirmQuit, ManualDialog
from tui.screens.picker import PickerScreen

ROOT = Path(__file__).resolve().parents[2]
P1 = CHANNELS.index("P1")


def rig_config(p1_max: float = 80.0):
    """The simulated rig with P1 limited to ``p1_max`` kPa, so limits differ between channels."""
    config = hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")
    channels = tuple(
        dataclasses.replace(c, p_max_kpa=p1_max) if c.name == "P1" else c for c in config.channels
    )
    return tolerant(dataclasses.replace(config, channels=channels))


class Twin:
    """A factory for the app: the real TrialRunner on the in-process simulated rig."""

    def __init__(self, config, out_dir: Path) -> None:
        self.config, self.out_dir = config, out_dir
        self.rig: SimulatedRig | None = None

    def __call__(self) -> RigConnection:
        self.rig = SimulatedRig(self.config)
        runner = TrialRunner(self.rig, self.config, out_dir=self.out_dir, loop_watchdog_s=LOOP_WATCHDOG_S)
        return RigConnection(runner, [self.rig.close])


@pytest.mark.timeout(30)
async def test_estop_from_the_picker_and_from_dialogs_vents_the_twin(tmp_path: Path) -> None:
    config = rig_config()
    twin = Twin(config, tmp_path / "runs")
    app = SoftHandApp(config, twin, write_trials(tmp_path / "trials"))
    async with app.run_test(size=(140, 44)) as pilot:
        await until(pilot, lambda: isinstance(app.screen, PickerScreen) and app.model.state == "IDLE")
        await pilot.press("space")  # on the picker
        await until(pilot, lambda: app.model.state == "FAULT", what="FAULT from the picker")
        assert twin.rig.truth().vented
        assert "E-STOP / FAULT" in screen_text(app), "the picker shows the banner too"
        await pilot.press("escape", "c")
        await until(pilot, lambda: app.model.state == "IDLE", what="cleared")
        await pilot.press("m")
        await until(pilot, lambda: isinstance(app.screen, ManualDialog))
        await pilot.press("space")  # in the manual dialog, with the input focused
        await until(pilot, lambda: app.model.state == "FAULT", what="FAULT from the manual dialog")
        assert twin.rig.truth().vented


@pytest.mark.timeout(30)
async def test_manual_angle_is_checked_against_the_fingers_reachable_range(tmp_path: Path) -> None:
    connection = FakeConnection()
    app = SoftHandApp(rig_config(), lambda: connection, tmp_path, open_picker=False)
    lo, hi = app.angle_ranges["F5"]
    async with app.run_test(size=(140, 44)) as pilot:
        await until(pilot, lambda: app.connection is not None)
        assert app.check_action("manual_angle", ()) is True
        await pilot.press("g")
        await until(pilot, lambda: isinstance(app.screen, ManualDialog) and app.screen.angle)
        app.screen.query_one(Select).value = "F5"
        await pilot.pause(0.1)
        await pilot.press(*str(round(hi + 5)), "enter")
        assert isinstance(app.screen, ManualDialog), "beyond F5's reachable range"
        assert f"F5 takes {lo:g} … {hi:g}°" in screen_text(app)
        await pilot.press("backspace", "backspace", "backspace", *"40", "enter")
        await until(pilot, lambda: ("set_manual_angle", ("F5", 40.0)) in connection.runner.calls, what="sent")
        await pilot.press("q")
        await until(pilot, lambda: connection.closed, 10.0, "the rig to close")


async def test_manual_setpoint_is_checked_against_the_chosen_channels_limits(tmp_path: Path) -> None:
    connection = FakeConnection()
    app = SoftHandApp(rig_config(p1_max=80.0), lambda: connection, tmp_path, open_picker=False)
    async with app.run_test(size=(140, 44)) as pilot:
        await until(pilot, lambda: app.connection is not None)
        assert app.check_action("manual", ()) is True
        assert app.check_action("start", ()) is None, "start is shown disabled without a loaded trial"
        await pilot.press("m")
        await until(pilot, lambda: isinstance(app.screen, ManualDialog))
        app.screen.query_one(Select).value = "P1"
        await pilot.pause(0.1)
        await pilot.press(*"100", "enter")
        assert isinstance(app.screen, ManualDialog), "100 kPa is above P1's 80 kPa"
        assert "P1 takes -60 … 80 kPa" in screen_text(app)
        await pilot.press("backspace", "backspace", "backspace", *"70", "enter")
        await until(pilot, lambda: ("set_manual", ("P1", 70.0)) in connection.runner.calls, what="set_manual")
        assert not isinstance(app.screen, ManualDialog)
        await pilot.press("m")
        await until(pilot, lambda: isinstance(app.screen, ManualDialog))
        await pilot.press(*"12", "escape")
        await until(pilot, lambda: not isinstance(app.screen, ManualDialog), what="cancel")
        assert connection.runner.names().count("set_manual") == 1, "cancel sends nothing"
        await pilot.press("q")  # idle: no question, closes
        await until(pilot, lambda: connection.closed, 10.0, "the rig to close")


@pytest.mark.timeout(30)
async def test_a_rig_that_cannot_be_opened_is_shown_offline(tmp_path: Path) -> None:
    def refuse():
        raise hal.LinkLost("modbus-tcp 127.0.0.1:1: connection refused; is the rig on?", "connection")

    app = SoftHandApp(rig_config(), refuse, tmp_path, open_picker=False)
    async with app.run_test(size=(140, 44)) as pilot:
        await until(pilot, lambda: "OFFLINE" in screen_text(app), what="the OFFLINE banner")
        assert "connection refused" in screen_text(app)
        await pilot.press("space")
        notes = [n.message for n in app._notifications]
        assert any("cannot e-stop: not connected" in n for n in notes)
        await pilot.press("q")
        await until(pilot, lambda: not app.is_running, 5.0, "the app to leave")


@pytest.mark.timeout(30)
async def test_a_fault_that_does_not_clear_says_so_and_quit_while_running_asks(tmp_path: Path) -> None:
    connection = FakeConnection()
    connection.runner.clear_ok = False
    app = SoftHandApp(rig_config(), lambda: connection, tmp_path, open_picker=False)
    async with app.run_test(size=(140, 44)) as pilot:
        await until(pilot, lambda: app.connection is not None)
        await pilot.press("r")
        assert any("no recording yet" in n.message for n in app._notifications)
        await pilot.press("space")
        await until(pilot, lambda: app.model.state == "FAULT")
        await pilot.press("c")
        await until(
            pilot,
            lambda: any("the fault is still there" in n.message for n in app._notifications),
            what="the refusal",
        )
        assert app.model.state == "FAULT"
        connection.runner.clear_ok = True
        await pilot.press("c")
        await until(pilot, lambda: app.model.state == "IDLE")
        connection.runner.load(type("T", (), {"name": "t"})())
        connection.runner.start()
        await until(pilot, lambda: app.model.state == "RUNNING")
        await pilot.press("q")
        await until(pilot, lambda: isinstance(app.screen, ConfirmQuit), what="the question")
        await pilot.press("y")
        await until(pilot, lambda: connection.closed, 5.0, "closing")
    assert connection.runner.names()[-2:] == ["abort", "close"], "a running trial is aborted, then closed"


@pytest.mark.timeout(30)
async def test_start_after_a_finished_trial_says_what_to_do(tmp_path: Path) -> None:
    connection = FakeConnection()
    app = SoftHandApp(rig_config(), lambda: connection, tmp_path, open_picker=False)
    async with app.run_test(size=(100, 40)) as pilot:
        await until(pilot, lambda: app.connection is not None)
        connection.runner.load(type("Trial", (), {"name": "grasp"})())
        connection.runner.start()
        connection.runner.finish(tmp_path / "runs" / "20261217-grasp")
        await until(pilot, lambda: app.model.state == "DONE", what="DONE")
        assert "run saved in" in screen_text(app) and "20261217-grasp" in screen_text(app)
        await pilot.press("s")
        await until(
            pilot,
            lambda: any("the trial has ended" in n.message for n in app._notifications),
            what="the notification",
        )
        assert connection.runner.names().count("start") == 1, "s after DONE starts nothing"
