"""The runner's state machine and interlocks against the in-process simulated rig (no sockets)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import hal
from analysis.runfolder import read_events, read_run, read_samples
from controller import ControllerError, RunnerState, TrialError, TrialRunner, parse_trial
from controller import events as ev
from hal.errors import LinkLost
from sim.twin import SimulatedRig

# A generous sensor timeout and loop watchdog: the test machine is shared and can stall a thread for a
# few hundred ms; the interlocks themselves are tested with injected faults below and in test_safety.
RIG = dataclasses.replace(
    hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml"), sensor_timeout_s=2.0
)


def trial(steps: str, name: str = "unit"):
    return parse_trial(f'[trial]\nname = "{name}"\n{steps}', "unit.toml", RIG)


SHORT = trial(
    """
[[steps]]
kind = "mark"
name = "grasp"
[[steps]]
kind = "ramp"
pressures_kpa = { F1 = 40, F3 = -20 }
duration_s = 0.3
[[steps]]
kind = "hold"
duration_s = 0.3
[[steps]]
kind = "mark"
name = "release"
[[steps]]
kind = "ramp"
pressures_kpa = { F1 = 0, F3 = 0 }
duration_s = 0.2
"""
)


class CountingRig:
    """The twin, with every call logged and optional faults: ``bad_read_at`` returns an over-pressure
    reading on F1 from that read on; ``lose_link_at`` raises LinkLost; ``crash_write_at`` raises."""

    def __init__(self, **faults):
        self.twin = SimulatedRig(RIG)
        self.calls: list[str] = []
        self.reads = 0
        self.writes = 0
        self.faults = faults
        self.trigger = None

    def read_pressures(self):
        self.reads += 1
        s = self.twin.read_pressures()
        if self.reads >= self.faults.get("lose_link_at", 1 << 60):
            self.calls.append("read-lost")
            raise LinkLost("link gone (test)", "connection")
        if self.reads >= self.faults.get("reset_at", 1 << 60):
            self.calls.append("read-reset")
            raise ConnectionResetError(104, "Connection reset by peer")
        if self.reads >= self.faults.get("bad_read_at", 1 << 60):
            kpa = s.kpa.copy()
            kpa[0] = 190.0
            self.calls.append("read-bad")
            return hal.PressureSample(s.t_ns, kpa)
        self.calls.append("read")
        return s

    def write_setpoints(self, kpa):
        self.writes += 1
        if self.writes >= self.faults.get("crash_write_at", 1 << 60):
            raise RuntimeError("driver bug (test)")
        self.calls.append("write")
        self.twin.write_setpoints(kpa)

    def vent(self, on=True):
        self.calls.append("vent" if on else "unvent")
        self.twin.vent(on)

    def __getattr__(self, name):
        return getattr(self.twin, name)


@pytest.fixture
def make(tmp_path):
    made = []

    def factory(rig=None, **kw):
        rig = rig or CountingRig()
        kw.setdefault("loop_watchdog_s", 2.0)
        runner = TrialRunner(rig, RIG, out_dir=tmp_path, **kw)
        made.append(runner)
        return runner, rig

    yield factory
    for r in made:
        r.close()


def states(q) -> list[str]:
    return [e.state.value for e in list(q.queue) if isinstance(e, ev.StateChanged)]


def test_trial_runs_to_done_records_and_ends_vented(make):
    runner, rig = make()
    q = runner.subscribe()
    runner.start_loop()
    runner.load(SHORT)
    assert runner.state is RunnerState.ARMED, runner.fault_reason
    run_dir = runner.start()
    assert runner.wait(10)
    assert runner.state is RunnerState.DONE
    assert states(q) == ["armed", "running", "done"]
    assert rig.twin.device.vent_coil, "a finished trial leaves the rig vented"
    assert rig.calls[-1] != "write" or "vent" in rig.calls[-60:]
    events = read_events(run_dir / "events.csv")  # the analysis engineer's readers accept the tables
    assert [e.name for e in events if e.kind == "mark"] == ["grasp", "release"]
    assert read_samples(run_dir / "samples.csv")["F1_setpoint_kpa"].max() == pytest.approx(40.0)
    summary = runner.summary
    assert summary["complete"] and summary["final_state"] == "done"
    n = summary["counts"]["samples"]
    rows = (run_dir / "samples.csv").read_text().splitlines()
    assert len(rows) == n + 1
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(n))
    assert summary["duration_s"] >= 0.8 and n >= 0.8 * 100 - summary["loop"]["overruns"] - 2
    f1 = [float(r.split(",")[3]) for r in rows[1:]]
    assert max(f1) == pytest.approx(40.0, abs=0.5)
    entities = {c.entity_path for c in RrdReader(run_dir / "trial.rrd").stream()}
    assert {"/rig/pressure_kpa/F1", "/rig/setpoint_kpa/F3", "/runner/state", "/hand/frame"} <= entities


def test_pause_takes_effect_at_the_step_boundary_and_resume_finishes(make):
    runner, _rig = make()
    q = runner.subscribe()
    runner.load(
        trial('[[steps]]\nkind = "hold"\nduration_s = 0.4\n[[steps]]\nkind = "hold"\nduration_s = 0.1\n')
    )
    runner.start()
    runner.pause()
    assert runner.wait(5, states=(RunnerState.PAUSED,))
    paused = next(
        e for e in list(q.queue) if isinstance(e, ev.StateChanged) and e.state is RunnerState.PAUSED
    )
    assert paused.t_s >= 0.39  # not before the first hold ended
    runner.resume()
    assert runner.wait(5)
    assert runner.state is RunnerState.DONE


def test_abort_vents(make):
    runner, rig = make()
    runner.load(
        trial(
            '[[steps]]\nkind = "set"\npressures_kpa = { F2 = 50 }\n[[steps]]\nkind = "hold"\nduration_s = 5\n'
        )
    )
    runner.start()
    runner.abort()
    assert runner.wait(5)
    assert runner.state is RunnerState.ABORTED
    assert rig.twin.device.vent_coil


def test_estop_latches_fault_until_cleared(make):
    runner, rig = make()
    runner.load(trial('[[steps]]\nkind = "hold"\nduration_s = 5\n'))
    runner.start()
    n = len(rig.calls)
    runner.estop("test e-stop")
    assert runner.state is RunnerState.FAULT and runner.fault_reason == "test e-stop"
    assert "vent" in rig.calls[n:]
    assert runner.wait(5)
    with pytest.raises(ControllerError):
        runner.start()
    assert runner.clear_fault()
    assert runner.state is RunnerState.IDLE


def test_over_pressure_vents_in_the_same_cycle(make):
    runner, rig = make(CountingRig(bad_read_at=30))
    runner.load(
        trial(
            '[[steps]]\nkind = "set"\npressures_kpa = { F1 = 30 }\n[[steps]]\nkind = "hold"\nduration_s = 5\n'
        )
    )
    runner.start()
    assert runner.wait(5)
    assert runner.state is RunnerState.FAULT
    assert "over-pressure on F1" in runner.fault_reason
    k = rig.calls.index("read-bad")
    assert rig.calls[k + 1] == "vent", rig.calls[k - 2 : k + 3]  # no write between the reading and the vent
    assert "write" not in rig.calls[k:]
    assert runner.summary["faults"][0]["reason"].startswith("over-pressure on F1")
    assert not runner.clear_fault()  # the cause is still there (F1 still reads 190 kPa)


def test_link_loss_trips_at_once(make):
    runner, rig = make(CountingRig(lose_link_at=20))
    runner.load(SHORT)
    runner.start()
    assert runner.wait(5)
    assert runner.state is RunnerState.FAULT and runner.fault_reason.startswith("link lost")
    k = rig.calls.index("read-lost")
    assert rig.calls[k + 1] == "vent"


def test_an_exception_in_the_loop_still_ends_vented(make):
    runner, rig = make(CountingRig(crash_write_at=10))
    runner.load(SHORT)
    runner.start()
    assert runner.wait(5)
    assert runner.state is RunnerState.FAULT and "control loop crashed" in runner.fault_reason
    assert rig.twin.device.vent_coil


def test_wait_timeout_faults(make):
    runner, _rig = make()
    runner.load(trial('[[steps]]\nkind = "wait"\nuntil = "F1_pressure_kpa >= 50"\ntimeout_s = 0.2\n'))
    runner.start()
    assert runner.wait(5)
    assert runner.state is RunnerState.FAULT and "not met within 0.2 s" in runner.fault_reason


def test_wait_continues_when_the_condition_holds(make):
    runner, rig = make()
    runner.load(
        trial(
            '[[steps]]\nkind = "set"\npressures_kpa = { F1 = 60 }\n'
            '[[steps]]\nkind = "wait"\nuntil = "F1_pressure_kpa >= 50"\ntimeout_s = 2\n'
        )
    )
    runner.start()
    assert runner.wait(5)
    assert runner.state is RunnerState.DONE
    assert rig.twin.truth().vented


def test_manual_mode_only_in_idle_and_within_limits(make):
    runner, rig = make()
    runner.start_loop()
    with pytest.raises(ValueError, match="outside its limits"):
        runner.set_manual("F1", 500)
    with pytest.raises(ValueError, match="unknown channel"):
        runner.set_manual("F9", 5)
    runner.set_manual("F2", 25.0)
    assert runner.wait(0.5, states=(RunnerState.ARMED,)) is False  # stays IDLE, holding F2
    assert rig.twin.truth().setpoint_kpa[1] == pytest.approx(25.0)
    runner.abort()
    assert runner.wait(1, states=(RunnerState.IDLE,))
    assert rig.twin.device.vent_coil


def test_a_trial_beyond_the_rigs_limits_is_refused_by_load(make):
    _runner, rig = make()
    tight = dataclasses.replace(
        RIG, channels=tuple(dataclasses.replace(c, p_max_kpa=20.0) for c in RIG.channels)
    )
    runner2 = TrialRunner(rig, tight, out_dir=None)
    try:
        with pytest.raises(TrialError, match="outside the rig's limits"):
            runner2.load(SHORT)
        assert runner2.state is RunnerState.IDLE
    finally:
        runner2.close()


def test_frames_are_paired_with_pressures_and_fit_the_analysis_contract(make, tmp_path):
    import cv2

    from hal.camera import ImageFolderSource
    from vision.calib import sim_calib

    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(6):  # small images: this is about pairing and the tables, not the picture
        cv2.imwrite(str(folder / f"{k:03d}.png"), np.full((48, 64, 3), 40 * k, np.uint8))
    camera = ImageFolderSource(folder)
    runner, _rig = make(camera=camera, calib=sim_calib(), frame_queue=10)
    q = runner.subscribe()
    runner.load(
        trial(
            '[[steps]]\nkind = "set"\npressures_kpa = { F1 = 20 }\n[[steps]]\nkind = "hold"\nduration_s = 1.0\n'
        )
    )
    run_dir = runner.start()
    assert runner.wait(10)
    run = read_run(run_dir)
    assert run.n_frames == 6
    assert np.all(~run.ok)  # recorded without reconstruction, and says so
    assert set(run.failure) == {"reconstruction off"}
    results = [e for e in list(q.queue) if isinstance(e, ev.FrameResult)]
    assert sorted(e.frame for e in results) == list(range(6)) and not any(e.ok for e in results)
    # each frame got the pressures of the cycles around its arrival
    assert np.all(np.isfinite(run.pressure_kpa["F1"])) and np.all(np.isfinite(run.setpoint_kpa["F1"]))
    camera.close()


class StallingRig(CountingRig):
    """Reads hang for ``stall_s`` from read number ``stall_at`` on (a driver stuck in a call)."""

    def __init__(self, stall_at: int, stall_s: float):
        super().__init__()
        self.stall_at, self.stall_s = stall_at, stall_s
        import threading

        self.released = threading.Event()

    def read_pressures(self):
        if self.reads + 1 == self.stall_at:
            self.reads += 1
            self.calls.append("read-stalled")
            self.released.wait(self.stall_s)  # the stuck driver call being simulated
            return self.twin.read_pressures()
        return super().read_pressures()


def test_loop_watchdog_vents_a_stuck_loop_from_outside(make):
    # stalled longer than the loop watchdog (0.2 s), shorter than the device watchdog (0.5 s): the
    # loop watchdog's fault, not the device's trip read after the stall
    rig = StallingRig(stall_at=30, stall_s=0.4)
    runner, _ = make(rig, loop_watchdog_s=0.2)
    runner.load(SHORT)
    runner.start()
    assert runner.wait(10)
    assert runner.state is RunnerState.FAULT and "control loop stalled" in runner.fault_reason
    k = rig.calls.index("read-stalled")
    assert rig.calls[k + 1] == "vent"  # from the watchdog thread, while the loop was still stuck


def test_sensor_timeout_trips_when_reads_keep_failing(make):
    from hal.errors import BadReply

    class Garbled(CountingRig):
        def read_pressures(self):
            if self.reads >= 20:
                self.reads += 1
                self.calls.append("read-garbled")
                raise BadReply("reply makes no sense (test)")
            return super().read_pressures()

    config = dataclasses.replace(RIG, sensor_timeout_s=0.2)
    rig = Garbled()
    runner = TrialRunner(rig, config, SHORT, out_dir=None, loop_watchdog_s=2.0)
    try:
        runner.start()
        assert runner.wait(10)
        assert runner.state is RunnerState.FAULT and runner.fault_reason.startswith("sensor timeout")
        garbled = rig.calls.count("read-garbled")
        assert 15 <= garbled <= 25  # ~0.2 s of failed reads at 100 Hz before the trip
    finally:
        runner.close()


def test_pid_trial_reaches_its_setpoint_on_the_twin(make):
    runner, _ = make()
    t = parse_trial(
        '[trial]\nname = "pid"\n[control]\nmode = "pid"\n[control.pid]\nkp = 0.3\nki = 2.0\n'
        '[[steps]]\nkind = "set"\npressures_kpa = { F2 = 50 }\nramp_s = 0.2\n[[steps]]\nkind = "hold"\nduration_s = 0.8\n',
        "pid.toml",
        RIG,
    )
    runner.load(t)
    run_dir = runner.start()
    assert runner.wait(10) and runner.state is RunnerState.DONE
    samples = read_samples(run_dir / "samples.csv")
    tail = slice(-20, None)
    assert np.mean(samples["F2_pressure_kpa"][tail]) == pytest.approx(50.0, abs=2.0)
    # the PID's output is not the setpoint: it corrects for the plant's leak
    assert np.any(np.abs(samples["F2_output"] - samples["F2_setpoint_kpa"]) > 0.1)


def test_a_wait_on_an_angle_needs_online_reconstruction(make):
    runner, _ = make()
    t = trial('[[steps]]\nkind = "wait"\nuntil = "F3_theta_deg <= -20"\ntimeout_s = 2\n')
    with pytest.raises(TrialError, match=r"unit.toml:5: step 1 \(wait\): waits on F3_theta_deg"):
        runner.load(t)
    assert runner.state is RunnerState.IDLE


def test_an_unclassified_socket_error_is_a_lost_link_and_the_loop_lives_on(make):
    runner, rig = make(CountingRig(reset_at=20))
    runner.load(SHORT)
    runner.start()
    assert runner.wait(5)
    assert runner.state is RunnerState.FAULT and runner.fault_reason.startswith("link lost")
    k = rig.calls.index("read-reset")
    assert rig.calls[k + 1] == "vent"
    cycles = runner.stats()["loop_cycles"]
    assert runner.wait(0.2, states=(RunnerState.IDLE,)) is False
    assert runner.stats()["loop_cycles"] > cycles  # still cycling (reading, trying to vent), not crashed


def test_a_stall_latches_one_fault_with_one_event_and_one_row(make):
    # two stalls, the second long after the fault latched: one Fault event and one fault row, as long as
    # it stays latched (it used to repeat once per stall)
    class TwiceStalling(StallingRig):
        def read_pressures(self):
            if self.reads in (30, 60):
                self.reads += 1
                self.calls.append("read-stalled")
                self.released.wait(self.stall_s)
                return self.twin.read_pressures()
            return CountingRig.read_pressures(self)

    rig = TwiceStalling(stall_at=30, stall_s=0.6)
    runner, _ = make(rig, loop_watchdog_s=0.2)
    q = runner.subscribe(maxsize=100_000)
    runner.load(SHORT)
    run_dir = runner.start()
    assert runner.wait(10)
    assert runner.state is RunnerState.FAULT and "loop watchdog" in runner.fault_reason
    assert runner.wait(10, states=(RunnerState.FAULT,))
    # past the second stall, still latched
    assert not runner.wait(0.01, states=(RunnerState.IDLE,))
    assert wait_until(lambda: rig.calls.count("read-stalled") == 2 and rig.reads > 62)
    faults = [e for e in list(q.queue) if isinstance(e, ev.Fault)]
    assert len(faults) == 1, [f.reason for f in faults]
    rows = [e for e in read_events(run_dir / "events.csv") if e.kind == "fault"]
    assert len(rows) == 1


def test_a_stall_while_vented_is_a_log_line_not_a_fault(make):
    rig = StallingRig(stall_at=30, stall_s=0.6)
    runner, _ = make(rig, loop_watchdog_s=0.2)
    q = runner.subscribe(maxsize=100_000)
    runner.start_loop()  # IDLE: vented, nothing commanded
    assert wait_until(lambda: rig.reads > 40)
    assert runner.state is RunnerState.IDLE
    logs = [e.message for e in list(q.queue) if isinstance(e, ev.Log)]
    assert any("loop watchdog" in m and "while vented" in m for m in logs), logs
    assert not any(isinstance(e, ev.Fault) for e in list(q.queue))


def test_the_loop_watchdog_comes_from_the_rig_file(make):
    config = dataclasses.replace(RIG, loop_watchdog_s=0.7)
    runner = TrialRunner(CountingRig(), config, out_dir=None)
    try:
        assert runner.loop_watchdog_s == 0.7
        assert TrialRunner(CountingRig(), RIG, out_dir=None).loop_watchdog_s == RIG.loop_watchdog_s == 0.25
    finally:
        runner.close()


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes (a condition, never a fixed sleep)."""
    import threading
    import time

    deadline = time.monotonic() + timeout_s
    tick = threading.Event()
    while not predicate():
        if time.monotonic() > deadline:
            return False
        tick.wait(0.01)
    return True
