"""``softhand run`` of a trial that holds F1 at 40 kPa, returned once the plant's F1 is up (for tests that
break something mid-trial).

    proc = run_holding(sim, rig_path, folder)      # a Popen; stdout is the run's --json summary

A run that ends before F1 rises because its loop watchdog saw the loop stall (the 0.25 s loop watchdog
on a machine shared by many sessions: not what these tests are about) is started again, twice at most;
any other early end fails the test with the run's output.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from tests.system.runhelp import softhand, wait_for
from tests.system.simrig import SimRig

HOLD = """\
[trial]
name = "hold F1 for a fault"
[[steps]]
kind = "set"
pressures_kpa = { F1 = 40 }
ramp_s = 0.2
[[steps]]
kind = "hold"
duration_s = 8
"""


def run_holding(sim: SimRig, rig: Path, folder: Path) -> subprocess.Popen:
    trial = folder / "hold.toml"
    trial.write_text(HOLD, encoding="utf-8")
    out = err = ""
    for _ in range(3):
        proc = softhand(
            "run", str(trial), "--rig", str(rig), "--no-vision", "--out", str(folder / "runs"), "--json"
        )
        running = wait_for(
            lambda p=proc: sim.truth()["pressure_kpa"][0] > 15.0 or p.poll() is not None, 30.0, 0.05
        )
        if running and proc.poll() is None:
            return proc
        out, err = proc.communicate(timeout=60)
        if "loop watchdog" not in out + err:
            break
    raise AssertionError(f"the trial did not start holding F1: {out[-1500:]} {err[-1500:]}")
