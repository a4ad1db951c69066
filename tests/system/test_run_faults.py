"""Faults against ``softhand sim`` in another process: over-pressure, the sim killed, the controller
killed, Ctrl-C, and a stream of bad trial files that must never reach a device."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import signal
import threading
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from pymodbus.client import ModbusTcpClient
from rerun.error_utils import RerunWarning

import hal
from analysis.runfolder import read_events, read_run, read_samples
from controller import RunnerState, TrialRunner, parse_trial
from softhand.cli import main as softhand_main
from tests.system.runhelp import rig_file, rrd_contents, softhand, wait_for
from tests.system.simrig import LOADED_HOST_S, SimRig
from tests.unit.test_controller_trial import bad_trials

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

LOADED_HOST_MS = LOADED_HOST_S * 1e3  # what a loaded host's scheduler may add to the loop's reaction


def csv_rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


@pytest.mark.timeout(60)
@pytest.mark.exclusive  # one cycle's timing, in this process's own (not real-time) loop: the machine to itself
def test_over_pressure_vents_in_the_cycle_that_saw_it_and_latches(tmp_path):
    with SimRig() as sim:
        base = sim.rig_config()
        # the controller's limit on F1 is 40 kPa; a second Modbus client (a stuck valve, a rogue
        # program) drives F1 towards 150 kPa behind the controller's back
        config = dataclasses.replace(
            base,
            channels=tuple(
                dataclasses.replace(c, p_max_kpa=40.0) if c.name == "F1" else c for c in base.channels
            ),
        )
        rig = hal.open_rig(config)
        runner = TrialRunner(
            rig, config, parse_trial(HOLD_F1.format(kpa=20, hold=8), "t.toml"), out_dir=tmp_path
        )
        try:
            run_dir = runner.start()
            assert wait_for(lambda: sim.truth()["pressure_kpa"][0] > 15, 5)
            host, port = sim.address()
            rogue = ModbusTcpClient(host, port=port)
            assert rogue.connect()
            try:
                deadline = time.monotonic() + 5
                while runner.state is RunnerState.RUNNING and time.monotonic() < deadline:
                    rogue.write_register(0, 1500, device_id=1)  # F1 setpoint 150.0 kPa
                    # paced at ~500 Hz: it still outwrites the 100 Hz loop, without starving the sim's server
                    # of the time it needs to answer the controller's reads
                    time.sleep(0.002)
            finally:
                rogue.close()
            assert runner.wait(10)
            assert runner.state is RunnerState.FAULT
            assert runner.fault_reason.startswith("over-pressure on F1")
            samples = read_samples(run_dir / "samples.csv")
            over = [i for i, p in enumerate(samples["F1_pressure_kpa"]) if p > 45.0]
            k = over[0]
            # the cycle whose reading was over the limit is already a FAULT cycle: it vented, it did not write
            assert samples["state"][k] == "fault" and set(samples["state"][:k]) == {"running"}
            fault = next(e for e in read_events(run_dir / "events.csv") if e.kind == "fault")
            # detected by cycle k's own read: after the cycle began, and within one read attempt of the
            # link and the cycle's own work (the read's round trip is the server's, not the controller's)
            read_bound_s = config.transport.timeout_s + 1.0 / runner.rate_hz
            assert samples["time_s"][k] <= fault.time_s < samples["time_s"][k] + read_bound_s
            device = sim.control.device()
            assert device["vent_coil"] is True
            assert wait_for(lambda: sim.truth()["vented"], 1)
            # latched: still FAULT a while later, and it clears only once the pressure is back
            assert not runner.wait(0.3, states=(RunnerState.IDLE,))
            assert runner.state is RunnerState.FAULT
            assert wait_for(runner.clear_fault, 5)
            assert runner.state is RunnerState.IDLE
        finally:
            runner.close()
            rig.close()


@pytest.mark.timeout(60)
def test_sim_killed_mid_trial_faults_within_100_ms(tmp_path):
    sim = SimRig().start()
    try:
        config = sim.rig_config()
        rig = hal.open_rig(config)
        runner = TrialRunner(
            rig, config, parse_trial(HOLD_F1.format(kpa=60, hold=8), "t.toml"), out_dir=tmp_path
        )
        try:
            run_dir = runner.start()
            assert wait_for(lambda: runner.stats()["cycles"] > 80, 10)
            t_kill = time.monotonic_ns()
            sim.proc.kill()
            assert runner.wait(10)
            assert runner.state is RunnerState.FAULT
            assert runner.fault_reason.startswith("link lost")
            fault_s = runner.summary["faults"][0]["time_s"]
            latency_ms = (runner.t0_ns + fault_s * 1e9 - t_kill) / 1e6
            assert 0 <= latency_ms < 100, latency_ms
            assert read_run_events_ok(run_dir)
        finally:
            runner.close()
            rig.close()
    finally:
        sim.stop()


def read_run_events_ok(run_dir: Path) -> bool:
    events = read_events(run_dir / "events.csv")
    return any(e.kind == "fault" and e.detail.startswith("link lost") for e in events)


@pytest.mark.timeout(120)
def test_controller_sigkill_leaves_the_rig_vented_and_the_run_readable(tmp_path):
    trial = tmp_path / "trial.toml"
    trial.write_text(HOLD_F1.format(kpa=80, hold=30), encoding="utf-8")
    with SimRig(camera=True, fps=10.0) as sim:
        rig = rig_file(sim, tmp_path)
        out = tmp_path / "runs"
        proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(out))
        try:
            run_dir = wait_for(lambda: next(out.glob("*"), None), 60)
            assert run_dir is not None, proc.stderr.read() if proc.poll() is not None else "no run folder"
            assert wait_for(
                lambda: csv_rows(run_dir / "samples.csv") > 150 and csv_rows(run_dir / "frames.csv") > 3, 60
            )
            assert sim.truth()["pressure_kpa"][0] > 60
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
        # the control loop's own process sees its front gone and vents on its way out (a killed loop
        # process, left to the device watchdog: tests/system/test_loop_process.py)
        assert wait_for(lambda: sim.truth()["pressure_kpa"][0] < 5, 3)
        assert sim.control.device()["vent_coil"] is True
    # everything up to the last flush loads
    samples = read_samples(run_dir / "samples.csv")
    n = len(samples["cycle"])
    assert n > 150 and list(samples["cycle"]) == list(range(n))
    run = read_run(run_dir)
    assert run.n_frames > 3
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False
    # a killed writer leaves no footer: rerun warns, then reads the file by a whole-file scan
    with pytest.warns(RerunWarning, match="no footer"):
        rows, timelines, _ = rrd_contents(run_dir / "trial.rrd")
    assert {"time", "cycle"} <= timelines
    # the recording holds the samples flushed before the kill (at most a flush interval behind the table)
    assert 0.5 * n <= rows["/rig/pressure_kpa/F1"] <= n


@pytest.mark.timeout(60)
def test_ctrl_c_once_pauses_at_the_step_boundary_twice_vents_and_aborts(tmp_path):
    trial = tmp_path / "trial.toml"
    trial.write_text(
        '[trial]\nname = "ctrl-c"\n[[steps]]\nkind = "set"\npressures_kpa = { F2 = 40 }\n'
        '[[steps]]\nkind = "hold"\nduration_s = 1.5\n[[steps]]\nkind = "hold"\nduration_s = 20\n',
        encoding="utf-8",
    )
    with SimRig() as sim:
        rig = rig_file(sim, tmp_path)
        out = tmp_path / "runs"
        proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(out), "--no-vision")
        try:
            run_dir = wait_for(lambda: next(out.glob("*"), None), 30)
            assert wait_for(lambda: csv_rows(run_dir / "samples.csv") > 20, 30)
            proc.send_signal(signal.SIGINT)

            def paused():
                return [
                    e for e in read_events(run_dir / "events.csv") if e.kind == "state" and e.name == "paused"
                ]

            got = wait_for(paused, 10)
            assert got and got[0].time_s >= 1.49  # at the end of the 1.5 s hold, not at the signal
            assert proc.poll() is None and sim.truth()["pressure_kpa"][1] > 30  # paused holds the setpoints
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == 130, err
        assert sim.control.device()["vent_coil"] is True
        assert wait_for(lambda: sim.truth()["pressure_kpa"][1] < 5, 3)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] and summary["final_state"] == "aborted"


@pytest.fixture(scope="module")
def idle_sim(tmp_path_factory):
    folder = tmp_path_factory.mktemp("badtrials")
    with SimRig() as sim:
        yield sim, rig_file(sim, folder), folder


@pytest.mark.timeout(120)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=bad_trials())
def test_bad_trial_files_exit_2_and_never_write_to_the_device(idle_sim, text):
    sim, rig, folder = idle_sim
    before = sim.control.device()
    path = folder / "bad.toml"
    path.write_text(text, encoding="utf-8")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = softhand_main(
            ["run", str(path), "--rig", str(rig), "--no-vision", "--out", str(folder / "runs")]
        )
    assert code == 2
    message = err.getvalue()
    assert message.startswith(f"softhand: error: {path}"), message
    assert message.count("\n") == 1  # one clear line, no traceback
    after = sim.control.device()
    assert after["writes"] == before["writes"] and after["last_write_ns"] == before["last_write_ns"]
    assert not (folder / "runs").exists()


def test_threads_left_behind_are_daemons():
    # the runner's threads must never keep a crashed CLI alive
    assert all(t.daemon for t in threading.enumerate() if t.name.startswith("controller-"))


@pytest.mark.timeout(90)
def test_terminal_ctrl_c_reaches_only_the_controller_not_the_sim_or_the_reconstruction(tmp_path):
    """A terminal's Ctrl-C goes to the whole foreground process group: with --sim the simulated rig and the
    reconstruction process must survive the first one (pause), and the second must abort, not fault."""
    import os

    trial = tmp_path / "trial.toml"
    trial.write_text(
        # holds of 0.5 s: the pause comes at the next step boundary, so within 0.5 s whenever Ctrl-C lands
        '[trial]\nname = "terminal ctrl-c"\n[[steps]]\nkind = "set"\npressures_kpa = { F2 = 40 }\n'
        '[[steps]]\nkind = "repeat"\ncount = 60\n  [[steps.steps]]\n  kind = "hold"\n  duration_s = 0.5\n',
        encoding="utf-8",
    )
    out = tmp_path / "runs"
    proc = softhand("run", str(trial), "--sim", "--fps", "10", "--out", str(out), start_new_session=True)
    try:
        run_dir = wait_for(lambda: next(out.glob("*"), None), 60)
        assert run_dir is not None
        assert wait_for(lambda: csv_rows(run_dir / "frames.csv") > 2, 60)
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal does
        assert wait_for(
            lambda: any(
                e.kind == "state" and e.name == "paused" for e in read_events(run_dir / "events.csv")
            ),
            10,
        )
        frames = csv_rows(run_dir / "frames.csv")
        assert wait_for(
            lambda: csv_rows(run_dir / "frames.csv") > frames + 3, 10
        )  # camera and vision live on
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, err
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["final_state"] == "aborted" and summary["faults"] == [], summary["faults"]


@pytest.mark.timeout(60)
def test_sigterm_vents_and_aborts(tmp_path):
    trial = tmp_path / "trial.toml"
    trial.write_text(HOLD_F1.format(kpa=50, hold=20), encoding="utf-8")
    with SimRig() as sim:
        rig = rig_file(sim, tmp_path)
        out = tmp_path / "runs"
        proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(out), "--no-vision")
        try:
            run_dir = wait_for(lambda: next(out.glob("*"), None), 30)
            assert wait_for(lambda: sim.truth()["pressure_kpa"][0] > 40, 30)
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == 130, err
        assert sim.control.device()["vent_coil"] is True
        assert not sim.control.device()["tripped"]  # vented by the controller, not left to the watchdog
    assert json.loads((run_dir / "summary.json").read_text())["final_state"] == "aborted"


@pytest.mark.timeout(60)
def test_sim_hung_mid_trial_faults_after_the_link_budget_and_its_watchdog_vents(tmp_path):
    """SIGSTOP: the rig stops answering without closing the connection (a hung I/O module). The controller
    calls the link lost after rig.toml's budget, timeout_s × (retries + 1) (150 ms for sim.toml; a rig
    that must fault within 100 ms sets e.g. 20 ms × 4, which this shared machine's stalls of the sim
    process would trip by themselves); when the module runs again its own watchdog has expired and it
    vents, whatever reaches it first. (A sim that dies outright faults within 100 ms: the test above.)"""
    sim = SimRig().start()
    try:
        config = sim.rig_config()
        budget_ms = config.transport.timeout_s * (config.transport.retries + 1) * 1e3
        rig = hal.open_rig(config)
        runner = TrialRunner(
            rig, config, parse_trial(HOLD_F1.format(kpa=60, hold=8), "t.toml"), out_dir=tmp_path
        )
        try:
            runner.start_loop()
            assert runner.state is RunnerState.ARMED, runner.fault_reason
            runner.start()
            assert wait_for(lambda: sim.truth()["pressure_kpa"][0] > 50, 10)
            t_stop = time.monotonic_ns()
            sim.proc.send_signal(signal.SIGSTOP)
            try:
                assert runner.wait(5)
            finally:
                # the fault lasts until the device watchdog's deadline (500 ms after its last write) has passed
                wait_for(lambda: time.monotonic_ns() - t_stop > 600_000_000, 2)
                sim.proc.send_signal(signal.SIGCONT)
            assert runner.state is RunnerState.FAULT and runner.fault_reason.startswith("link lost")
            latency_ms = (runner.t0_ns + runner.summary["faults"][0]["time_s"] * 1e9 - t_stop) / 1e6
            # the cycle that saw it started at most one period before the stop and waited out the budget: never
            # before it; after it by two periods and what a loaded host's scheduler adds to the loop's thread
            # (179 ms seen once against the budget's 150 in a make test beside the rest of the suite)
            late_ms = 2e3 / runner.rate_hz + LOADED_HOST_MS
            assert budget_ms - 2e3 / runner.rate_hz <= latency_ms <= budget_ms + late_ms, latency_ms
            assert wait_for(lambda: sim.control.device()["trips"] >= 1, 5)
            device = sim.control.device()
            # it tripped one watchdog period after the last write that reached it, just before the stop
            trip_after_stop_ms = (device["trip_ns"] - t_stop) / 1e6
            assert device["watchdog_ms"] - 60 <= trip_after_stop_ms <= device["watchdog_ms"] + 20, (
                trip_after_stop_ms
            )
            assert wait_for(lambda: sim.truth()["pressure_kpa"][0] < 5, 3)
        finally:
            runner.close()
            rig.close()
    finally:
        if sim.proc is not None and sim.proc.poll() is None:
            sim.proc.send_signal(signal.SIGCONT)
        sim.stop()
