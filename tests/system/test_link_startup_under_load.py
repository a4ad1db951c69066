"""Repeated start-ups of every link kind under a CPU hog never refuse to start.

``softhand sim`` in its own process serves all four link kinds (Modbus TCP, Modbus RTU on a pty,
RTU over TCP, the valve board on a pty). While two processes spin at normal priority (a CPU hog on a
2-core machine) and a thread of this process keeps taking the interpreter lock in long stretches (what
the main thread does when it imports scipy or decodes a frame while the link thread waits on its
reply), each kind is started up :data:`RUNS` times: open the rig (connect, warm up, arm the watchdog),
start the control loop, load and start a 0.1 s trial and let it finish. Every start-up must succeed
and every trial end ``done``; the rig's own default timeouts (50 ms, 2 retries) are kept, since telling
a slow host from a dead device is what is tested. No timing is asserted; the run prints how long each
kind took.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest

import hal
from controller import RunnerState, TrialRunner, parse_trial
from tests.system.simrig import SimRig

RUNS = 20
KINDS = ("modbus-tcp", "modbus-rtu", "modbus-rtu-tcp", "ascii-serial")
SHORT = '[trial]\nname = "start-up"\n[[steps]]\nkind = "hold"\nduration_s = 0.1\n'


class GilHog:
    """A thread that holds the interpreter lock ~20-40 ms at a time (sorting a long list is one C call
    that never lets go), every 0.1 s, until stopped: the stall the main thread's imports made."""

    def __init__(self) -> None:
        self.data = list(range(300_000, 0, -1))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.wait(0.1):
            sorted(self.data)

    def __enter__(self) -> GilHog:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)


class CpuHog:
    """``n`` processes spinning at normal priority; ended by their own handles."""

    def __init__(self, n: int = 2) -> None:
        self.procs = [
            subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
            for _ in range(n)
        ]

    def __enter__(self) -> CpuHog:
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self.procs:
            p.kill()
            p.wait(10)


def start_up(config: hal.RigConfig) -> str:
    """One start-up: ``""`` when the trial started and finished, else what went wrong."""
    try:
        rig = hal.open_rig(config)
    except hal.HalError as exc:
        return f"open: {exc}"
    # the loop watchdog is another piece's (and the machine is shared): only the link is tested here
    runner = TrialRunner(rig, config, out_dir=None, loop_watchdog_s=5.0)
    try:
        runner.start_loop()
        runner.load(parse_trial(SHORT, "start-up.toml", config))
        runner.start()
        if not runner.wait(10):
            return "the 0.1 s trial did not end in 10 s"
        if runner.state is not RunnerState.DONE:
            return f"ended {runner.state.value}: {runner.fault_reason}"
        return ""
    except Exception as exc:  # what a refusal to start looks like, reported per run
        return f"{type(exc).__name__}: {exc}"
    finally:
        runner.close()
        rig.close()


def machine_is_shared_beyond_measure() -> bool:
    """More runnable work than twice the cores before the hog starts: another session's load, under
    which no 50 ms deadline says anything about softhand (the hog is what this test adds)."""
    return os.getloadavg()[0] > 2 * (os.cpu_count() or 1)


@pytest.mark.exclusive  # its hog spins on every core: nothing else may run beside it
@pytest.mark.timeout(600)
@pytest.mark.skipif(
    machine_is_shared_beyond_measure(),
    reason=f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores before the hog: not a measurement",
)
def test_twenty_start_ups_of_each_link_kind_under_a_cpu_hog_never_refuse(capsys) -> None:
    failures: dict[str, list[str]] = {}
    took: dict[str, float] = {}
    with SimRig(rtu_pty=True, rtu_tcp=True, board_pty=True) as sim, CpuHog(2), GilHog():
        for kind in KINDS:
            config = sim.rig_config(kind)
            t0 = time.monotonic()
            failures[kind] = [why for _ in range(RUNS) if (why := start_up(config))]
            took[kind] = time.monotonic() - t0
    with capsys.disabled():
        for kind in KINDS:
            print(f"\n{kind}: {RUNS} start-ups in {took[kind]:.1f} s, {len(failures[kind])} refused")
    assert not any(failures.values()), failures
