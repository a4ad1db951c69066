"""The TUI through Textual's pilot on the real runner and a simulated rig in another process (Modbus TCP).

Pick a trial, start it, see the pressures move, pause and resume, e-stop (the sim reports itself vented
and the banner shows FAULT), clear the fault, set a channel by hand, open the recording, quit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from kinematics.names import CHANNELS
from softhand.commands.tui import make_factory
from tests.system.simrig import SimRig
from tests.system.tui_helpers import LOOP_WATCHDOG_S, screen_text, tolerant, until, write_trials
from tui.app import SoftHandApp
from tui.screens.dialogs import ConfirmQuit, ManualDialog
from tui.screens.picker import PickerScreen

F1 = CHANNELS.index("F1")


def truth_kpa(sim: SimRig) -> np.ndarray:
    return np.array(sim.truth()["pressure_kpa"])


@pytest.mark.timeout(60)
async def test_pick_start_pause_resume_estop_clear_manual_rerun_quit(tmp_path: Path) -> None:
    trials = write_trials(tmp_path / "trials")
    opened = tmp_path / "viewer_argv.txt"
    # a viewer that only writes down what it was asked to open (the real one needs a display)
    viewer = [sys.executable, "-c", f"import sys; open({str(opened)!r}, 'w').write(sys.argv[1])"]
    with SimRig() as sim:
        config = tolerant(sim.rig_config())
        factory = make_factory(
            config,
            camera_source=None,
            reconstructor=None,
            out_dir=tmp_path / "runs",
            rate_hz=100.0,
            loop_watchdog_s=LOOP_WATCHDOG_S,
        )
        app = SoftHandApp(config, factory, trials, viewer=viewer)
        async with app.run_test(size=(150, 48)) as pilot:
            # the picker comes up with both trials; the broken one shows its error and cannot be loaded
            await until(pilot, lambda: isinstance(app.screen, PickerScreen), what="the picker")
            # the loop's process starts, opens the rig and cycles before the app is connected
            await until(pilot, lambda: app.connection is not None, 60.0, "the runner to connect")
            await until(pilot, lambda: app.model.state == "IDLE", what="the runner to be idle")
            await pilot.press("down")
            await until(pilot, lambda: "cannot run" in screen_text(app), what="the broken trial's error")
            assert "F1" in screen_text(app) and "400" in screen_text(app)
            await pilot.press("enter")
            await pilot.pause(0.2)
            assert isinstance(app.screen, PickerScreen), "a broken trial must not be loaded"
            await pilot.press("up", "enter")
            await until(pilot, lambda: app.model.state == "ARMED", what="ARMED")
            assert not isinstance(app.screen, PickerScreen)

            # start: pressures follow the plan on the rig and on the screen
            await pilot.press("s")
            await until(pilot, lambda: app.model.state == "RUNNING", what="RUNNING")
            await until(pilot, lambda: app.model.pressures_kpa[F1] > 40, what="F1 to rise on screen")
            assert truth_kpa(sim)[F1] > 30, "the simulated rig's chamber is pressurised"
            assert "RUNNING" in screen_text(app)

            # pause at the next step boundary, then resume
            await pilot.press("p")
            await until(pilot, lambda: app.model.state == "PAUSED", what="PAUSED")
            assert "PAUSED" in screen_text(app)
            await pilot.press("p")
            await until(pilot, lambda: app.model.state == "RUNNING", what="RUNNING again")

            # e-stop: the rig vents and the banner says FAULT with the reason
            await pilot.press("space")
            await until(pilot, lambda: app.model.state == "FAULT", what="FAULT")
            await until(pilot, lambda: sim.truth()["vented"], 2.0, "the simulated rig to vent")
            await until(pilot, lambda: abs(truth_kpa(sim)[F1]) < 5.0, 2.0, "F1 to drop to atmosphere")
            text = screen_text(app)
            assert "E-STOP / FAULT" in text and "operator e-stop" in text

            # the recording of the interrupted trial opens in the viewer (here: the argv recorder)
            await pilot.press("r")
            run_dir = app.connection.runner.run_dir
            await until(pilot, opened.exists, 10.0, "the viewer to start")
            assert opened.read_text() == str(run_dir / "trial.rrd")

            # clear the fault: back to IDLE
            await pilot.press("c")
            await until(pilot, lambda: app.model.state == "IDLE", what="IDLE after clear")

            # manual mode: out of limits is refused in the dialog, within limits reaches the rig
            await pilot.press("m")
            await until(pilot, lambda: isinstance(app.screen, ManualDialog), what="the manual dialog")
            await pilot.press(*"500", "enter")
            assert isinstance(app.screen, ManualDialog), "500 kPa is beyond F1's limit"
            assert "F1 takes -60 … 150 kPa" in screen_text(app)
            await pilot.press("backspace", "backspace", "backspace", *"60", "enter")
            await until(pilot, lambda: not isinstance(app.screen, ManualDialog), what="the dialog to close")
            await until(pilot, lambda: truth_kpa(sim)[F1] > 45, 5.0, "F1 held at 60 kPa by hand")

            # quit from IDLE does not ask; it vents and closes the rig
            await pilot.press("q")
            # the runner's close ends the loop's process (it vents and closes the rig), then the app exits
            await until(
                pilot, lambda: app.return_value is not None, 20.0, "the rig to close and the app to exit"
            )
        assert app.return_value == 0
        await_vented = sim.truth()
        assert await_vented["vented"] or abs(await_vented["pressure_kpa"][F1]) < 5.0


@pytest.mark.timeout(60)
async def test_quit_during_a_trial_asks_then_aborts_and_vents(tmp_path: Path) -> None:
    trials = write_trials(tmp_path / "trials")
    with SimRig() as sim:
        config = tolerant(sim.rig_config())
        factory = make_factory(
            config,
            camera_source=None,
            reconstructor=None,
            out_dir=tmp_path / "runs",
            rate_hz=100.0,
            loop_watchdog_s=LOOP_WATCHDOG_S,
        )
        app = SoftHandApp(config, factory, trials)
        async with app.run_test(size=(150, 48)) as pilot:
            await until(
                pilot, lambda: isinstance(app.screen, PickerScreen) and app.connection is not None, 60.0
            )
            await until(pilot, lambda: app.model.state == "IDLE")
            await pilot.press("down", "down", "enter")  # the long hold
            await until(pilot, lambda: app.model.state == "ARMED")
            await pilot.press("s")
            await until(pilot, lambda: app.model.pressures_kpa[F1] > 30, what="the trial to pressurise F1")
            await pilot.press("q")
            await until(pilot, lambda: isinstance(app.screen, ConfirmQuit), what="the question")
            await pilot.press("n")
            await until(pilot, lambda: not isinstance(app.screen, ConfirmQuit))
            assert app.model.state == "RUNNING", "answering no keeps the trial running"
            await pilot.press("q")
            await until(pilot, lambda: isinstance(app.screen, ConfirmQuit))
            await pilot.press("y")
            # the runner's close ends the loop's process (it vents and closes the rig), then the app exits
            await until(
                pilot, lambda: app.return_value is not None, 20.0, "the rig to close and the app to exit"
            )
        assert app.connection.runner.state.name == "ABORTED"
        assert sim.truth()["vented"], "leaving vents the rig"
