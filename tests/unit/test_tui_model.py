"""LiveModel: the controller's events folded into what the live view shows."""

from __future__ import annotations

import math

import numpy as np

from controller.events import (
    Fault,
    FrameResult,
    Log,
    Mark,
    RunnerState,
    Sample,
    StateChanged,
    Stats,
    StepStarted,
)
from tui.model import HISTORY, LiveModel


def test_state_fault_and_step_follow_the_events() -> None:
    m = LiveModel()
    m.apply(StateChanged(0.0, RunnerState.ARMED, RunnerState.IDLE, "loaded grasp"))
    m.apply(StateChanged(0.0, RunnerState.RUNNING, RunnerState.ARMED, ""))
    m.apply(StepStarted(0.1, 0, "ramp", "ramp F1 to 80 kPa over 1 s"))
    assert (m.state, m.step) == ("RUNNING", "step 1 ramp: ramp F1 to 80 kPa over 1 s")
    m.apply(Fault(1.2, "F1 over-pressure: 171 kPa > 155 kPa", "F1"))
    m.apply(StateChanged(1.2, RunnerState.FAULT, RunnerState.RUNNING, "F1 over-pressure: 171 kPa > 155 kPa"))
    assert m.state == "FAULT" and "over-pressure" in m.fault_reason and m.step == ""
    m.apply(StateChanged(3.0, RunnerState.IDLE, RunnerState.FAULT, "fault cleared"))
    assert m.state == "IDLE" and m.fault_reason == ""
    texts = [line.text for line in m.take_log()]
    assert "FAULT on F1: F1 over-pressure: 171 kPa > 155 kPa" in texts
    assert "RUNNING → FAULT: F1 over-pressure: 171 kPa > 155 kPa" in texts
    assert m.take_log() == [], "lines are handed out once"


def test_samples_keep_latest_values_and_a_bounded_history() -> None:
    m = LiveModel()
    for i in range(HISTORY + 50):
        kpa = np.full(9, float(i))
        m.apply(Sample(i * 0.05, i * 5, kpa + 1.0, kpa, np.full(9, 0.5)))
    assert m.pressures_kpa[0] == HISTORY + 49 and m.setpoints_kpa[0] == HISTORY + 50
    assert m.cycle == (HISTORY + 49) * 5
    assert len(m.history["P3"]) == HISTORY and m.history["P3"][0] == 50.0


def test_frames_keep_the_last_known_angle_and_count_the_rate() -> None:
    m = LiveModel()
    m.apply(FrameResult(0.0, 0, True, np.array([10.0, 11, 12, 13, 14, 15]), "", 20.0))
    m.apply(FrameResult(0.03, 1, False, np.array([np.nan, 21, np.nan, 23, 24, 25]), "F1 hidden", 22.0))
    assert m.theta_deg.tolist() == [10.0, 21, 12, 23, 24, 25]
    assert m.last_failure == "F1 hidden" and m.latency_ms == 22.0
    assert m.reconstruction_rate() == 0.5
    assert (m.frames_ok, m.frames_failed) == (1, 1)  # a failed frame is one the reconstruction took
    m.apply(
        Stats(1.0, {"frames": 40, "reconstructed": 30, "link": {"errors": {"timeout": 2, "bad_frame": 1}}})
    )
    assert m.reconstruction_rate() == 0.75, "the runner's own count wins once it reports one"
    assert m.link_errors() == 3


def test_marks_logs_and_unknown_events_reach_the_log() -> None:
    m = LiveModel()
    m.apply(Mark(0.5, "grasp"))
    m.apply(Log(0.6, "WARNING", "frame 12 dropped"))
    m.apply(object())
    lines = m.take_log()
    assert [(line.level, line.text) for line in lines[:2]] == [
        ("mark", "mark grasp"),
        ("warning", "frame 12 dropped"),
    ]
    assert len(lines) == 3
    assert math.isnan(LiveModel().reconstruction_rate())


def test_a_mark_step_is_logged_once() -> None:
    m = LiveModel()
    m.apply(StepStarted(0.5, 2, "mark", "mark grasp"))
    m.apply(Mark(0.5, "grasp"))
    assert [line.text for line in m.take_log()] == ["mark grasp"]


def test_a_fault_remembers_whether_it_ended_a_trial() -> None:
    m = LiveModel()
    m.apply(StateChanged(0.0, RunnerState.FAULT, RunnerState.IDLE, "operator e-stop"))
    assert not m.fault_ended_trial, "an e-stop while idle leaves no run folder of its own"
    m.apply(StateChanged(1.0, RunnerState.IDLE, RunnerState.FAULT, "fault cleared"))
    m.apply(StateChanged(2.0, RunnerState.FAULT, RunnerState.RUNNING, "F1 over-pressure"))
    assert m.fault_ended_trial


def test_a_trials_events_carry_trial_time_and_the_others_session_time() -> None:
    session = iter([100.0, 102.5, 110.0, 111.0])  # the TUI's clock: made at 100 s
    m = LiveModel(session_clock=lambda: next(session))
    m.apply(StateChanged(7.0, RunnerState.ARMED, RunnerState.IDLE, "loaded grasp"))  # loop time 7 s
    m.apply(StateChanged(0.0, RunnerState.RUNNING, RunnerState.ARMED, "started grasp"))
    m.apply(Mark(0.5, "grasp"))
    m.apply(StateChanged(1.5, RunnerState.PAUSED, RunnerState.RUNNING, "paused"))
    m.apply(StateChanged(2.5, RunnerState.RUNNING, RunnerState.PAUSED, "resumed"))
    m.apply(StateChanged(4.0, RunnerState.DONE, RunnerState.RUNNING, "trial complete"))
    m.apply(Log(4.2, "info", "run saved"))  # after the trial: the loop's clock again, so the session's
    m.apply(StateChanged(20.0, RunnerState.FAULT, RunnerState.DONE, "operator e-stop"))
    got = [(line.clock, line.t_s, line.text.split(":")[0]) for line in m.take_log()]
    assert got == [
        ("session", 2.5, "IDLE → ARMED"),
        ("trial", 0.0, "ARMED → RUNNING"),
        ("trial", 0.5, "mark grasp"),
        ("trial", 1.5, "RUNNING → PAUSED"),
        ("trial", 2.5, "PAUSED → RUNNING"),
        ("trial", 4.0, "RUNNING → DONE"),
        ("session", 10.0, "run saved"),
        ("session", 11.0, "DONE → FAULT"),
    ]


def test_a_fault_in_a_trial_is_on_the_trial_clock() -> None:
    m = LiveModel(session_clock=lambda: 50.0)
    m.apply(StateChanged(0.0, RunnerState.RUNNING, RunnerState.ARMED, ""))
    m.apply(Fault(3.2, "F1 over-pressure", "F1"))
    m.apply(StateChanged(3.2, RunnerState.FAULT, RunnerState.RUNNING, "F1 over-pressure"))
    m.apply(StateChanged(9.0, RunnerState.IDLE, RunnerState.FAULT, "fault cleared"))
    assert [(line.clock, line.t_s) for line in m.take_log()] == [
        ("trial", 0.0),
        ("trial", 3.2),
        ("trial", 3.2),
        ("session", 0.0),
    ]
