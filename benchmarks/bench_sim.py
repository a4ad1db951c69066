"""The simulated rig's own CPU use: idle with no client, and behind a 100 Hz control cycle.

``softhand sim`` (no camera) runs in its own process; its CPU time (user + system, from
``/proc/PID/stat``) is read before and after a ``WINDOW_S`` window and printed as a share of one core.

- idle: nothing connected. Target (issue "Real time under load"): at most 5 % of a core.
- polled: a bare pymodbus client makes the runner's cycle at 100 Hz (read the nine input registers,
  write the nine setpoint registers) with the hand held still at 20 kPa and the device watchdog armed,
  as ``softhand run`` does. Printed beside the idle figure (the issue saw 60-75 % of a core; no target of
  its own), with the cycle rate reached and the sim's CPU time per cycle (what to compare when a loaded
  machine keeps the client below 100 Hz); the client's own CPU is not counted.

CPU time, not wall time, so other processes sharing the machine do not inflate the figure (they may
still slow it a little through shared caches).
"""

from __future__ import annotations

import os
import time

from pymodbus.client import ModbusTcpClient

from sim.process import SimProcess

WINDOW_S = 10.0
TARGET_IDLE = 0.05  # share of one core
CYCLE_S = 0.01
N = 9


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, seconds (fields 14 and 15 of /proc/PID/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        stat = f.read()
    fields = stat[stat.rindex(")") + 2 :].split()  # the command name may hold spaces: split after it
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _share(pid: int, during) -> tuple[float, object]:
    """Share of one core process ``pid`` used while ``during()`` ran, and what it returned."""
    c0, t0 = cpu_seconds(pid), time.monotonic()
    result = during()
    return (cpu_seconds(pid) - c0) / (time.monotonic() - t0), result


def _poll(client: ModbusTcpClient, seconds: float) -> int:
    """The runner's cycle at 100 Hz on an absolute schedule: read the pressures, write the setpoints.
    Returns the number of cycles made (fewer than 100 a second when the machine is too loaded)."""
    values = [200] * N  # 20.0 kPa, int16 at 0.1 kPa
    start = time.monotonic()
    k = 0
    done = 0
    while (now := time.monotonic()) - start < seconds:
        r = client.read_input_registers(0, count=N, device_id=1)
        w = client.write_registers(0, values, device_id=1)
        if r.isError() or w.isError():
            raise RuntimeError("the simulated rig answered with an error")
        k += 1
        done += 1
        delay = start + k * CYCLE_S - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif now - start > k * CYCLE_S + 0.1:  # far behind (a loaded machine): do not burst to catch up
            k = int((now - start) / CYCLE_S)
    return done


def run() -> list[str]:
    with SimProcess(startup_timeout_s=90.0) as sim:  # a loaded machine imports slowly
        pid = sim.proc.pid  # type: ignore[union-attr]
        time.sleep(1.0)  # let start-up (imports, first allocations) finish
        idle, _ = _share(pid, lambda: time.sleep(WINDOW_S))
        host, port = sim.address()
        client = ModbusTcpClient(host, port=port, timeout=1.0)
        if not client.connect():
            raise RuntimeError(f"cannot connect to the simulated rig at {host}:{port}")
        try:
            client.write_register(100, 1000, device_id=1)  # the device watchdog armed at 1 s
            _poll(client, 1.0)
            polled, cycles = _share(pid, lambda: _poll(client, WINDOW_S))
        finally:
            client.close()
    verdict = "met" if idle <= TARGET_IDLE else "NOT met"
    return [
        f"sim idle, no client: {idle * 100:.1f} % of a core over {WINDOW_S:g} s = "
        f"{idle / TARGET_IDLE:.2f}× the {TARGET_IDLE * 100:.0f} % target ({verdict})",
        f"sim behind a 100 Hz client (read 9 + write 9 registers, hand still): {polled * 100:.1f} % of a core "
        f"at {cycles / WINDOW_S:.0f} cycles/s, {polled * WINDOW_S / max(cycles, 1) * 1e3:.2f} ms of CPU per cycle",
    ]
