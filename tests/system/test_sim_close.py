"""What a rig leaves on the device after a close: vented, its watchdog disarmed and the pump off, so the
device does not trip 500 ms after every run (issue 15)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import hal
from sim.process import ROOT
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


@pytest.mark.timeout(60)
def test_a_sim_started_by_a_process_that_is_killed_stops_by_itself(tmp_path) -> None:
    """``softhand run --sim`` starts its sim in a process group of its own (the terminal's Ctrl-C is the
    controller's); killed with SIGKILL it cannot stop it, so the sim watches its parent and stops."""
    import contextlib
    import os
    import signal
    import subprocess
    import sys

    from tests.system.runhelp import wait_for

    code = (
        "import sys, time\n"
        "from sim.process import SimProcess\n"
        "sim = SimProcess(own_process_group=True).start()\n"
        "print(sim.proc.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    sim_pid = None
    try:
        sim_pid = int(parent.stdout.readline())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)

        def gone() -> bool:
            try:
                with open(f"/proc/{sim_pid}/stat") as f:
                    return f.read().split(")")[-1].split()[0] == "Z"  # a zombie has ended
            except FileNotFoundError:
                return True

        assert wait_for(gone, 10), "the orphaned sim is still running"
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.stdout.close()
        parent.wait(10)
        if sim_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(sim_pid, signal.SIGKILL)
