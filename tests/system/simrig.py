"""``softhand sim`` in a subprocess for system tests (see :mod:`sim.process`).

    from tests.system.simrig import SimRig
    with SimRig(rtu_pty=True, board_pty=True) as sim:
        rig = hal.open_rig(sim.rig_config())        # pointed at this sim's Modbus TCP port
        sim.control.fault("no_reply", count=1)      # sim.control.SimControl
        sim.truth()                                 # the plant's ground truth

``SimRig(port=0, rtu_pty=..., rtu_tcp=..., board_pty=..., camera=..., camera_port=0, fps=30, seed=0)``;
``sim.endpoints`` maps ``modbus-tcp``, ``modbus-rtu-tcp``, ``modbus-rtu``, ``serial-board``, ``control``
and ``camera`` to what the sim printed; ``sim.stop(signal)`` returns its exit code.
The ``sim_rig`` fixture in tests/system/conftest.py yields a started one (RTU and board ptys, no camera).
"""

from __future__ import annotations

from sim.process import ENDPOINT_NAMES, ROOT, SIM_TOML, SimProcess

#: what a loaded host's scheduler may add to a reaction that the code bounds (s): the parallel test pass
#: keeps both cores busy, and a woken thread can wait tens of milliseconds for one
LOADED_HOST_S = 0.04

SimRig = SimProcess

__all__ = ["ENDPOINT_NAMES", "ROOT", "SIM_TOML", "SimRig"]
