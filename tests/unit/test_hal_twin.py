"""The in-process simulated twin: the rig roles, the device watchdog and the setpoint guard."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hal
from hal import roles
from sim.twin import ManualClock, SimulatedRig

SIM = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml"


@pytest.fixture
def twin() -> tuple[SimulatedRig, ManualClock]:
    clock = ManualClock(10**12)
    return SimulatedRig(hal.load_rig(SIM), seed=0, clock=clock), clock


def test_the_twin_satisfies_every_role(twin) -> None:
    rig, _ = twin
    for role in (roles.PressureInputs, roles.PressureSetpoints, roles.Pump, roles.Vent, roles.DeviceWatchdog):
        assert isinstance(rig, role)
    assert isinstance(rig, roles.Rig)
    assert isinstance(rig.trigger, roles.DigitalOutput)


def test_setpoints_drive_pressures_on_the_manual_clock(twin) -> None:
    rig, clock = twin
    target = np.array([100, 50, -40, 0, 0, 0, 0, 0, 20.0])
    for _ in range(100):
        rig.write_setpoints(target)
        clock.advance(0.01)
    sample = rig.read_pressures()
    assert sample.t_ns == clock()
    assert np.allclose(sample.kpa, target, atol=1.5)
    t_ns, config = rig.hand_config()
    assert t_ns == clock() and config.theta[0] > 0 > config.theta[2]


def test_watchdog_trips_latches_and_clears(twin) -> None:
    rig, clock = twin
    rig.write_setpoints(np.full(9, 80.0))
    clock.advance(0.4)
    rig.read_pressures()  # reading is not a write: it does not feed the watchdog
    assert not rig.read_status().watchdog_tripped
    clock.advance(0.2)
    status = rig.read_status()
    assert status.watchdog_tripped and status.raw & 1
    dev = rig.device
    assert dev.trips == 1 and dev.trip_ns - dev.last_write_ns == 500 * 1_000_000
    clock.advance(0.5)
    assert np.all(np.abs(rig.truth().pressure_kpa) < 2.0), "vented"
    rig.write_setpoints(np.full(9, 80.0))  # ignored while latched
    clock.advance(0.3)
    assert np.all(np.abs(rig.read_pressures().kpa) < 2.0)
    rig.clear_trip()
    assert not rig.read_status().watchdog_tripped
    for _ in range(50):
        rig.write_setpoints(np.full(9, 80.0))
        clock.advance(0.02)
    assert np.allclose(rig.read_pressures().kpa, 80.0, atol=1.5)


def test_a_write_after_the_deadline_finds_the_watchdog_tripped(twin) -> None:
    """The module's request path syncs, then writes. A stall between the two past the watchdog's deadline
    (a hung module, SIGSTOP in the system tests): the watchdog tripped at the deadline, and the write that
    comes after it neither feeds it nor acts."""
    rig, clock = twin
    dev = rig.device
    dev.set_watchdog(500)
    dev.set_setpoints(np.full(9, 80.0))
    first = dev.last_write_ns
    clock.advance(0.3)
    dev.advance()  # a request's sync, within the deadline
    clock.advance(0.4)  # the stall, past it
    dev.set_setpoints(np.full(9, 90.0))  # that request's write
    assert dev.trips == 1 and dev.trip_ns - first == 500 * 1_000_000
    clock.advance(0.5)
    dev.advance()
    assert dev.tripped and np.all(np.abs(dev.plant.state().pressure_kpa) < 2.0), "vented"


def test_arming_or_clearing_the_watchdog_starts_its_count_then(twin) -> None:
    """Writing the timeout after a long while unarmed does not trip it at once, nor does clearing a trip
    long after it latched: the count starts with that write (a deadline that passed before it still trips
    first)."""
    rig, clock = twin
    dev = rig.device
    dev.set_watchdog(0)
    clock.advance(2.0)
    dev.set_watchdog(500)
    assert not dev.tripped
    clock.advance(0.6)
    dev.advance()
    assert dev.tripped and dev.trips == 1
    clock.advance(3.0)
    dev.clear_trip()
    assert not dev.tripped
    clock.advance(0.4)
    dev.advance()
    assert not dev.tripped
    clock.advance(0.2)
    dev.advance()
    assert dev.tripped and dev.trips == 2


def test_setpoints_outside_the_limits_are_refused_before_anything_moves(twin) -> None:
    rig, _ = twin
    with pytest.raises(hal.HalError, match=r"setpoint F3 = 200 kPa is outside \[-60, 150\] kPa"):
        rig.write_setpoints(np.array([0, 0, 200.0, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(hal.HalError, match="shape"):
        rig.write_setpoints(np.zeros(8))
    with pytest.raises(hal.HalError, match="finite"):
        rig.write_setpoints(np.array([np.nan] + [0.0] * 8))
    assert np.all(rig.device.plant.setpoint == 0)


def test_close_vents_and_plant_faults_apply(twin) -> None:
    rig, clock = twin
    rig.faults.set("pump_failure")
    for _ in range(30):
        rig.write_setpoints(np.full(9, 80.0))
        clock.advance(0.02)
    assert np.all(rig.read_pressures().kpa < 3.0)
    assert not rig.read_status().pump_on
    rig.faults.clear()
    rig.close()
    assert rig.device.plant.vented
    with pytest.raises(hal.HalError, match="closed"):
        rig.read_pressures()
