"""The control loop in its own process (controller.ProcessRunner) against ``softhand sim`` in another one:
the loop's process stopped (SIGSTOP) faults and vents; killed, the front latches FAULT, the device watchdog
vents and the run folder is finished; the front killed, the loop's process vents and exits; a trial in the
TUI under a CPU hog on both cores finishes without a fault."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from analysis.runfolder import read_events
from controller import ProcessRunner, RunnerState, parse_trial
from controller import events as ev
from softhand.commands.tui import make_factory
from tests.system.runhelp import wait_for
from tests.system.simrig import SimRig
from tests.system.tui_helpers import until, write_trials
from tui.app import SoftHandApp
from tui.screens.picker import PickerScreen

HOLD_F1 = """\
[trial]
name = "hold F1"
[[steps]]
kind = "set"
pressures_kpa = {{ F1 = {kpa} }}
ramp_s = 0.3
[[steps]]
kind = "hold"
duration_s = {hold}
"""


def f1_kpa(sim: SimRig) -> float:
    return float(sim.truth()["pressure_kpa"][0])


def faults(q) -> list[ev.Fault]:
    out = []
    while not q.empty():
        e = q.get_nowait()
        if isinstance(e, ev.Fault):
            out.append(e)
    return out


@pytest.mark.timeout(90)
def test_loop_process_stopped_for_half_a_second_faults_once_and_vents(tmp_path):
    with SimRig() as sim:
        config = sim.rig_config()
        # the device's own watchdog well beyond the stall: at its 500 ms it raced the loop watchdog (a loaded
        # front saw the stall late, and the resumed loop's first read found the device tripped)
        config = dataclasses.replace(config, watchdog=dataclasses.replace(config.watchdog, timeout_ms=3000))
        runner = ProcessRunner(
            config, parse_trial(HOLD_F1.format(kpa=60, hold=30), "t.toml"), out_dir=tmp_path
        )
        try:
            q = runner.subscribe(maxsize=100_000)
            assert runner.loop_pid is not None and runner.loop_pid != os.getpid()
            run_dir = runner.start()
            assert wait_for(lambda: f1_kpa(sim) > 50, 20), "the trial pressurises F1"
            pid = runner.loop_pid
            os.kill(pid, signal.SIGSTOP)
            resume = threading.Timer(0.5, os.kill, (pid, signal.SIGCONT))
            resume.start()
            try:
                assert runner.wait(20, states=(RunnerState.FAULT,))
            finally:
                resume.join()
                os.kill(pid, signal.SIGCONT)  # whatever happened above, never leave it stopped
            assert "loop watchdog" in runner.fault_reason, runner.fault_reason
            assert wait_for(lambda: f1_kpa(sim) < 5, 5), "the rig vents"
            # latched, and said once: one Fault event and one fault row however long it stays latched
            assert not runner.wait(1.0, states=(RunnerState.IDLE,))
            assert [e.reason for e in faults(q)] == [runner.fault_reason]
            assert runner.wait(30)
            rows = [e for e in read_events(run_dir / "events.csv") if e.kind == "fault"]
            assert len(rows) == 1 and "loop watchdog" in rows[0].detail
            summary = json.loads((run_dir / "summary.json").read_text())
            assert summary["final_state"] == "fault" and summary["loop"]["own_process"] is True
            assert summary["loop"]["worst_gap_ms"] >= 250.0  # the stall is in the loop's own timing
        finally:
            runner.close()


@pytest.mark.timeout(90)
def test_loop_process_killed_faults_the_front_finishes_the_run_and_the_device_watchdog_vents(tmp_path):
    with SimRig() as sim:
        runner = ProcessRunner(
            sim.rig_config(), parse_trial(HOLD_F1.format(kpa=60, hold=30), "t.toml"), out_dir=tmp_path
        )
        try:
            run_dir = runner.start()
            assert wait_for(lambda: f1_kpa(sim) > 50, 20)
            os.kill(runner.loop_pid, signal.SIGKILL)
            assert runner.wait(30)
            assert runner.state is RunnerState.FAULT
            assert "control loop's process ended" in runner.fault_reason
            assert wait_for(lambda: sim.control.device()["tripped"], 3), "nobody feeds the device watchdog"
            assert wait_for(lambda: f1_kpa(sim) < 5, 3)
            summary = json.loads((run_dir / "summary.json").read_text())
            assert summary["complete"] is True and summary["final_state"] == "fault"
            assert summary["counts"]["samples"] > 0
        finally:
            runner.close()


@pytest.mark.timeout(90)
def test_front_killed_the_loop_process_vents_closes_the_rig_and_exits(tmp_path):
    script = (
        "import sys, time\n"
        "from controller import ProcessRunner, parse_trial\n"
        "import hal\n"
        "config = hal.load_rig(sys.argv[1])\n"
        f"trial = parse_trial({HOLD_F1.format(kpa=60, hold=60)!r}, 't.toml')\n"
        "runner = ProcessRunner(config, trial, out_dir=None)\n"
        "runner.start()\n"
        "print(runner.loop_pid, flush=True)\n"
        "time.sleep(120)\n"
    )
    with SimRig() as sim:
        from tests.system.runhelp import rig_file

        rig = rig_file(sim, tmp_path)
        front = subprocess.Popen([sys.executable, "-c", script, str(rig)], stdout=subprocess.PIPE, text=True)
        try:
            loop_pid = int(front.stdout.readline())
            assert wait_for(lambda: f1_kpa(sim) > 50, 20)
            front.kill()
            front.wait(10)
            assert wait_for(lambda: not _alive(loop_pid), 10), "the loop's process exits with its front"
            assert wait_for(lambda: f1_kpa(sim) < 5, 3), "and vents on its way out"
            assert sim.control.device()["vent_coil"] is True
        finally:
            if front.poll() is None:
                front.kill()
            front.communicate()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (not yet reaped by its parent, which is gone) counts as ended
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


HOG = "while True: pass"


@pytest.mark.exclusive  # its hog spins on every core: nothing else may run beside it
@pytest.mark.timeout(120)
async def test_tui_trial_under_a_cpu_hog_on_both_cores_finishes_without_a_fault(tmp_path: Path) -> None:
    """Two processes spinning at normal priority for the whole trial; the loop keeps the default loop
    watchdog (0.25 s) and the rig file's link budget. (The simulated device shares these two cores with
    the hog; a machine already loaded far beyond its cores starves the simulator itself, and its link
    faults however the loop keeps its schedule.)"""
    trials = write_trials(tmp_path / "trials")
    with SimRig() as sim:
        config = sim.rig_config()
        factory = make_factory(
            config, camera_source=None, reconstructor=None, out_dir=tmp_path / "runs", rate_hz=100.0
        )
        app = SoftHandApp(config, factory, trials)
        hogs: list[subprocess.Popen] = []
        try:
            async with app.run_test(size=(150, 48)) as pilot:
                connected = lambda: app.connection is not None or app.connect_error  # noqa: E731
                await until(pilot, connected, 60.0, "the runner to connect")
                assert app.connection is not None, app.connect_error
                await until(pilot, lambda: isinstance(app.screen, PickerScreen), what="the picker")
                runner = app.connection.runner
                assert runner.loop_watchdog_s == 0.25 and runner.state is RunnerState.IDLE
                await pilot.press("enter")  # the short grasp
                await until(pilot, lambda: app.model.state == "ARMED", what="ARMED")
                hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(2)]
                await pilot.press("s")
                await until(pilot, lambda: app.model.state == "RUNNING", 30.0, "RUNNING")
                await until(pilot, lambda: app.model.state != "RUNNING", 60.0, "the trial to end")
                assert app.model.state == "DONE", (runner.fault_reason, list(app.model.log)[-5:])
                for hog in hogs:
                    assert hog.poll() is None, "the hog ran through the whole trial"
                await until(pilot, lambda: runner.summary is not None, 30.0, "the run folder")
                loop = runner.summary["loop"]
                assert loop["own_process"] is True and loop["cycles"] > 0
                assert "within 1 ms" in _live_text(app) and "worst gap" in _live_text(app)
                await pilot.press("q")
                await until(pilot, lambda: app.return_value is not None, 20.0, "the app to exit")
        finally:
            for hog in hogs:
                hog.kill()
                hog.wait(5)


def _live_text(app) -> str:
    from tests.system.tui_helpers import screen_text

    return screen_text(app)
