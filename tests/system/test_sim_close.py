"""What a rig leaves on the device after a close: vented, its watchdog disarmed and the pump off, so the
device does not trip 500 ms after every run (issue 15)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import hal
from tests.system.simrig import SimRig


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["modbus-tcp", "ascii-serial"])
def test_close_vents_then_disarms_the_watchdog_and_switches_the_pump_off(kind: str) -> None:
    with SimRig(board_pty=kind == "ascii-serial") as sim:
        rig = hal.open_rig(sim.rig_config(kind))
        rig.vent(False)
        rig.set_pump(True)
        rig.write_setpoints(np.full(9, 40.0))
        assert sim.control.device()["watchdog_ms"] == 500
        rig.close()
        device = sim.control.device()
        assert device["vent_coil"] and sim.truth()["vented"]
        assert device["watchdog_ms"] == 0, "disarmed"
        assert not device["status_word"] & 1 << 2, "pump off"
        time.sleep(0.7)  # longer than the watchdog was armed for
        assert not sim.control.device()["tripped"]
