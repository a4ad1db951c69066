"""The simulator's register memory agrees with its state: after a watchdog trip and a clear, the
holding registers read back 0 kPa over Modbus ("after clearing every setpoint is 0 kPa", docs/hal.md)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import hal
from sim.app import wait_until
from tests.system.simrig import SimRig


@pytest.mark.timeout(60)
def test_holding_registers_read_zero_after_a_trip_and_a_clear(sim_rig: SimRig) -> None:
    rig = hal.open_rig(sim_rig.rig_config())
    try:
        rig.vent(False)
        rig.write_setpoints(np.full(9, 50.0))
        # int16 at 0.1 kPa: 50 kPa is 500 in every setpoint register
        assert rig.link.read_holding_registers(0, 9) == [500] * 9
        # no valid write for longer than the 500 ms watchdog: it trips and latches
        time.sleep(0.7)
        assert wait_until(lambda: rig.read_status().watchdog_tripped, 3.0)
        rig.clear_trip()
        assert not rig.read_status().watchdog_tripped
        assert rig.link.read_holding_registers(0, 9) == [0] * 9
        assert sim_rig.truth()["setpoint_kpa"] == [0.0] * 9
    finally:
        rig.close()
