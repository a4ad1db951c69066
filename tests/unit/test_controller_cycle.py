"""The control cycle against a small fake rig: read before write, a trip vents in the same cycle and the
state machine latches FAULT; a vented rig is only fed, never written."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

import hal
from controller import parse_trial
from controller.cycle import ControlCycle
from controller.events import EventBus, RunnerState
from controller.machine import MachineSettings, StateMachine, channel_controller
from controller.program import compile_program
from controller.safety import SafetyMonitor
from controller.sync import SampleHistory
from hal.errors import BadReply, LinkLost
from kinematics.names import CHANNELS

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")
N = len(CHANNELS)


class FakeRig:
    """The calls of :class:`hal.roles.Rig` the cycle makes, logged; ``kpa`` is what the next read returns
    (an exception instance is raised instead)."""

    trigger = None

    def __init__(self) -> None:
        self.kpa: np.ndarray | Exception = np.zeros(N)
        self.calls: list[str] = []
        self.written: list[np.ndarray] = []

    def read_pressures(self) -> hal.PressureSample:
        self.calls.append("read")
        if isinstance(self.kpa, Exception):
            raise self.kpa
        return hal.PressureSample(0, self.kpa.copy())

    def write_setpoints(self, kpa: np.ndarray) -> None:
        self.calls.append("write")
        self.written.append(np.array(kpa))

    def vent(self, on: bool = True) -> None:
        self.calls.append("vent" if on else "unvent")

    def feed_watchdog(self) -> None:
        self.calls.append("feed")

    def withhold_watchdog(self) -> None:
        self.calls.append("withhold")

    def resume_watchdog(self) -> None:
        self.calls.append("resume")

    def read_status(self) -> hal.RigStatus:
        return hal.RigStatus(watchdog_tripped=False, relief_open=False, pump_on=True)

    def clear_trip(self) -> None:
        self.calls.append("clear_trip")

    def set_pump(self, on: bool) -> None:
        self.calls.append("pump")

    def arm_watchdog(self, timeout_ms: int | None = None) -> None: ...

    def link_stats(self) -> dict:
        return {}

    def close(self) -> None: ...


def over(channel: str = "F1") -> np.ndarray:
    kpa = np.zeros(N)
    kpa[CHANNELS.index(channel)] = RIG.p_max_kpa[CHANNELS.index(channel)] + 20.0
    return kpa


@pytest.fixture
def io():
    rig = FakeRig()
    return rig, ControlCycle(rig, SafetyMonitor(RIG), channel_controller(RIG))


def test_reads_judges_then_writes_the_shaped_command(io):
    rig, cycle = io
    reading = cycle.read(0)
    assert reading.trip is None and rig.calls == ["read"]
    target = np.full(N, 100.0)
    act = cycle.actuate(target, reading.measured, 0.01, regulate=False, vented=False)
    assert rig.calls == ["read", "write"]
    np.testing.assert_allclose(act.command, np.array(RIG.max_slew_kpa_s) * 0.01)  # slew-limited
    np.testing.assert_allclose(rig.written[-1], act.outputs)


def test_over_pressure_and_a_lost_link_trip_a_failed_read_does_not(io):
    rig, cycle = io
    rig.kpa = over("F3")
    trip = cycle.read(0).trip
    assert trip is not None and trip.channel == "F3" and "over-pressure on F3" in trip.reason
    rig.kpa = BadReply("garbled (test)")
    reading = cycle.read(1)
    assert reading.trip is None and reading.kpa is None and np.isnan(reading.measured).all()
    assert [n.key for n in reading.notices] == ["read"] and cycle.link_errors == 1
    rig.kpa = LinkLost("gone (test)", "connection")
    assert "link lost" in cycle.read(2).trip.reason and not cycle.last_read_ok


def test_vented_holds_vent_then_feeds_and_never_writes(io):
    rig, cycle = io
    act = cycle.actuate(np.full(N, 50.0), np.zeros(N), 0.01, regulate=False, vented=True)
    assert rig.calls == ["vent"] and not act.outputs.any() and not act.command.any()
    cycle.actuate(np.full(N, 50.0), np.zeros(N), 0.01, regulate=False, vented=True)
    assert rig.calls == ["vent", "feed"] and rig.written == []


def test_a_trip_vents_in_its_cycle_and_latches_fault(io):
    rig, cycle = io
    t = [0]
    m = StateMachine(
        RIG, cycle, EventBus(), SampleHistory(256), MachineSettings(100.0), lambda: t[0], lambda: False
    )
    hold = parse_trial('[trial]\nname = "c"\n[[steps]]\nkind = "hold"\nduration_s = 1\n', "c.toml", RIG)
    m.load(hold, compile_program(hold))
    m.begin(None, None)
    assert m.state is RunnerState.RUNNING

    def cycle_at(ms: int) -> None:
        t[0] = ms * 1_000_000
        m.cycle_started(t[0])
        m.cycle(t[0], 0.01, dict)

    cycle_at(0)
    assert rig.calls[-2:] == ["read", "write"]
    rig.calls.clear()
    rig.kpa = over()
    cycle_at(10)
    # vented in the cycle that saw it: no write; the device watchdog no longer fed
    assert rig.calls == ["read", "vent", "withhold"]
    assert m.state is RunnerState.FAULT and "over-pressure on F1" in m.fault_reason
    rig.kpa = np.zeros(N)  # the cause is gone, but the fault stays latched
    for k in range(2, 6):
        cycle_at(10 * k)
    assert m.state is RunnerState.FAULT and "write" not in rig.calls and "feed" not in rig.calls
    assert m.clear_fault() and m.state is RunnerState.IDLE


def test_the_cycle_holds_no_reference_to_a_runner(io):
    _, cycle = io
    assert not any(isinstance(v, threading.Thread) for v in vars(cycle).values())
    assert {type(v).__name__ for v in vars(cycle).values()} <= {
        "FakeRig",
        "SafetyMonitor",
        "ChannelController",
        "ndarray",
        "bool",
        "int",
        "NoneType",
    }
