"""The program player on its own: a short trial stepped through with synthetic time and pressures."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import hal
from controller import events as ev
from controller import parse_trial
from controller.player import ProgramPlayer
from controller.program import compile_program
from kinematics.names import CHANNELS

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")
F1, F3 = CHANNELS.index("F1"), CHANNELS.index("F3")
P = np.zeros(len(CHANNELS))


def player(steps: str) -> ProgramPlayer:
    return ProgramPlayer(compile_program(parse_trial(f'[trial]\nname = "p"\n{steps}', "p.toml", RIG)))


GRASP = """
[[steps]]
kind = "mark"
name = "grasp"
[[steps]]
kind = "ramp"
pressures_kpa = { F1 = 40, F3 = -20 }
duration_s = 1.0
[[steps]]
kind = "wait"
until = "F1_pressure_kpa >= 35"
timeout_s = 2.0
[[steps]]
kind = "hold"
duration_s = 0.5
[[steps]]
kind = "set"
pressures_kpa = { F1 = 0, F3 = 0 }
"""


def kinds(events):
    return [type(e).__name__ for e in events]


def test_a_trial_stepped_through_gives_its_targets_and_events():
    pl = player(GRASP)
    out = pl.step(0.0, P)
    # the mark and the ramp's start in the same cycle: a mark takes no time
    assert kinds(out.events) == ["StepStarted", "Mark", "StepStarted"]
    assert out.events[1] == ev.Mark(0.0, "grasp")
    assert [e.kind for e in out.events if isinstance(e, ev.StepStarted)] == ["mark", "ramp"]
    np.testing.assert_allclose(out.target, 0.0)

    out = pl.step(0.5, P)
    assert out.events == [] and not out.done
    assert out.target[F1] == pytest.approx(20.0) and out.target[F3] == pytest.approx(-10.0)

    out = pl.step(1.0, P)  # the ramp ends; the wait starts and F1 reads 0: it waits
    assert kinds(out.events) == ["StepStarted"] and out.events[0].kind == "wait"
    assert out.target[F1] == pytest.approx(40.0)

    p = P.copy()
    p[F1] = 30.0
    assert pl.step(1.5, p).events == []  # below the threshold: still waiting, target held
    p[F1] = 36.0
    out = pl.step(1.6, p)
    assert kinds(out.events) == ["Log", "StepStarted"]
    assert "after 0.60 s" in out.events[0].message and out.events[1].kind == "hold"

    assert not pl.step(2.0, p).done  # the hold runs 1.6 .. 2.1 s
    out = pl.step(2.1, p)
    assert out.done and out.events[-1].kind == "set"
    np.testing.assert_allclose(out.target, 0.0)
    assert pl.finished


def test_a_pause_stops_at_the_next_step_boundary_and_resumes_there():
    pl = player(GRASP)
    pl.step(0.0, P)
    out = pl.step(0.5, P, pause_at_boundary=True)
    assert not out.paused  # mid-ramp: no boundary yet
    out = pl.step(1.0, P, pause_at_boundary=True)
    assert out.paused and out.events == [] and out.target[F1] == pytest.approx(40.0)
    pl.restart_action()
    out = pl.step(5.0, P)  # the wait starts at resume time, not when the ramp ended
    assert kinds(out.events) == ["StepStarted"] and out.events[0].kind == "wait"
    assert pl.step(6.9, P).trip is None
    trip = pl.step(7.0, P).trip
    assert trip is not None and "not met within 2 s" in trip.reason


def test_a_wait_that_times_out_may_continue_and_an_angle_wait_reads_the_angles():
    pl = player(
        '[[steps]]\nkind = "wait"\nuntil = "F1_pressure_kpa >= 35"\ntimeout_s = 0.5\non_timeout = "continue"\n'
        '[[steps]]\nkind = "wait"\nuntil = "F4_theta_deg <= -10"\ntimeout_s = 5\n'
    )
    pl.step(0.0, None)  # no reading: the condition cannot hold
    out = pl.step(0.5, None)
    assert out.trip is None and "not met in 0.5 s" in out.events[0].message
    assert not pl.step(1.0, P, {"F4_theta_deg": 0.0}).done
    out = pl.step(1.1, P, {"F4_theta_deg": -12.0})
    assert out.done and out.trip is None


def test_instant_sets_complete_in_the_cycle_they_start():
    pl = player(
        '[[steps]]\nkind = "set"\npressures_kpa = { F1 = 10 }\n[[steps]]\nkind = "mark"\nname = "m"\n'
    )
    out = pl.step(0.0, P)
    assert out.done and out.target[F1] == 10.0
    assert kinds(out.events) == ["StepStarted", "StepStarted", "Mark"]


def test_the_player_does_not_touch_the_program():
    program = compile_program(parse_trial(f'[trial]\nname = "p"\n{GRASP}', "p.toml", RIG))
    before = [dataclasses.astuple(a) for a in program]
    pl = ProgramPlayer(program)
    for t in np.arange(0.0, 4.0, 0.01):
        pl.step(float(t), np.full(len(CHANNELS), 36.0))
    assert pl.finished and [dataclasses.astuple(a) for a in program] == before
