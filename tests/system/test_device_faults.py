"""The device side of safety against ``softhand sim`` in its own process, through ``softhand run``:

- a device that trips mid-trial (its watchdog, a relief valve: the simulator's fault injection) FAULTs the
  run with exit code 3 and an event naming the status bit;
- after a lost link the controller's own vent reaches the device (the valve board's ``VENT 1``, the Modbus
  vent coil) while the device still hears it, and then the device watchdog is left to starve.

Both link kinds a user has: Modbus TCP and the line-based valve board on a pseudo-terminal.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from tests.system.holdrun import run_holding
from tests.system.runhelp import rig_file, wait_for
from tests.system.simrig import ROOT, SimRig

BOARD_TOML = ROOT / "examples" / "rigs" / "board.toml"

#: timeouts for a machine shared by many sessions (what these tests check is not how fast a link is)
TOLERANT = {"timeout_s = 0.05": "timeout_s = 0.2", "sensor_timeout_s = 0.2": "sensor_timeout_s = 1.0"}
#: a link that is lost after 2 attempts of 0.1 s: sooner than the loop watchdog's 0.25 s
LOSABLE = {
    "timeout_s = 0.05": "timeout_s = 0.1",
    "retries = 2": "retries = 1",
    "sensor_timeout_s = 0.2": "sensor_timeout_s = 1.0",
}


def rig_for(sim: SimRig, kind: str, folder: Path, tolerant: bool = True) -> Path:
    """A rig file for ``kind``'s endpoint of ``sim``: sim.toml for Modbus TCP, board.toml for the board;
    with :data:`TOLERANT`'s timeouts, or (not ``tolerant``) :data:`LOSABLE`'s."""
    changes = TOLERANT if tolerant else LOSABLE
    if kind == "modbus-tcp":
        return rig_file(sim, folder, **changes)
    text = BOARD_TOML.read_text(encoding="utf-8")
    for old, new in changes.items():
        text = text.replace(old, new)
    text = re.sub(r'(?m)^device = "[^"]*"', f'device = "{sim.endpoints["serial-board"]}"', text, count=1)
    path = folder / "board.toml"
    path.write_text(text, encoding="utf-8")
    return path


def start_run(sim: SimRig, kind: str, folder: Path, tolerant: bool = True):
    return run_holding(sim, rig_for(sim, kind, folder, tolerant), folder)


def event_rows(summary: dict) -> list[dict[str, str]]:
    with open(Path(summary["run_dir"]) / "events.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.mark.timeout(90)
@pytest.mark.parametrize(
    ("kind", "fault", "bit"),
    [
        ("modbus-tcp", "device_trip", "watchdog_tripped"),
        ("ascii-serial", "device_trip", "watchdog_tripped"),
        ("modbus-tcp", "relief_open", "relief_open"),
        ("ascii-serial", "relief_open", "relief_open"),
    ],
)
def test_a_device_that_trips_mid_trial_faults_the_run(
    tmp_path: Path, kind: str, fault: str, bit: str
) -> None:
    with SimRig(board_pty=True) as sim:
        proc = start_run(sim, kind, tmp_path)
        sim.control.fault(fault, count=1) if fault == "device_trip" else sim.control.fault(fault)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 3, (out[-2000:], err[-2000:])
        summary = json.loads(out)
        assert summary["final_state"] == "fault"
        assert f"status bit {bit}" in summary["fault_reason"], summary["fault_reason"]
        rows = event_rows(summary)
        faults = [r for r in rows if r["kind"] == "fault"]
        assert faults and faults[0]["name"] == f"status:{bit}" and bit in faults[0]["detail"], rows
        times = [float(r["time_s"]) for r in rows]
        assert times == sorted(times), "events.csv rows are in time order"
        assert sim.truth()["vented"], "the hand ends vented"


@pytest.mark.timeout(90)
@pytest.mark.parametrize("kind", ["modbus-tcp", "ascii-serial"])
def test_after_a_lost_link_the_controllers_vent_reaches_the_device(tmp_path: Path, kind: str) -> None:
    with SimRig(board_pty=True) as sim:
        proc = start_run(sim, kind, tmp_path, tolerant=False)  # the link is to be lost
        before = sim.control.device()
        assert not before["vent_coil"] and not before["tripped"]
        # the device hears every request and answers none: the link is lost, the port still writable
        sim.control.fault("no_reply")
        out, err = proc.communicate(timeout=60)
        after = sim.control.device()
        assert proc.returncode == 3, (out[-2000:], err[-2000:])
        summary = json.loads(out)
        assert "link lost" in summary["fault_reason"], summary["fault_reason"]
        # the vent command got through (it is what the device heard), not only the device's watchdog
        assert after["vent_coil"], after
        # and nothing fed the watchdog after the vent: it tripped, the run's close could not disarm it
        assert wait_for(lambda: sim.control.device()["tripped"], 10.0, 0.05), sim.control.device()
        assert after["watchdog_ms"] == 500
