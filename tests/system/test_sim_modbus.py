"""The simulated rig in another process, driven through the HAL over real sockets and a real pty."""

from __future__ import annotations

import shutil
import signal
import subprocess
import time

import numpy as np
import pytest

import hal
from kinematics.names import CHANNELS
from sim.app import wait_until
from tests.system.simrig import SimRig

STEP = np.array([80.0, 120.0, -40.0, 30.0, 60.0, -20.0, 20.0, 100.0, -50.0])


def _settle(rig, target: np.ndarray, tol: float = 2.0, timeout_s: float = 3.0) -> list[np.ndarray]:
    """Read until every channel is within ``tol`` of ``target``; returns the readings on the way."""
    seen: list[np.ndarray] = []

    def close() -> bool:
        rig.write_setpoints(target)  # feeds the watchdog too
        seen.append(rig.read_pressures().kpa)
        return bool(np.all(np.abs(seen[-1] - target) < tol))

    assert wait_until(close, timeout_s), f"pressures {seen[-1]} did not settle at {target}"
    return seen


@pytest.mark.timeout(60)
def test_pressures_rise_and_settle_with_the_plant_dynamics(sim_rig: SimRig) -> None:
    rig = hal.open_rig(sim_rig.rig_config())
    try:
        rig.vent(False)
        start = rig.read_pressures()
        assert np.all(np.abs(start.kpa) < 2.0)
        t0 = time.monotonic_ns()
        # settled to 1 kPa: the control cycle's read below is held to 2 (a channel creeping in from one side
        # was 1.9 kPa off when settled to 2, and 2.0 off a read later)
        seen = _settle(rig, STEP, tol=1.0)
        settle_s = (time.monotonic_ns() - t0) / 1e9
        # Not instantaneous: the valve and the compliance take time, and on the way the channel passes
        # through intermediate pressures.
        f2 = np.array([s[1] for s in seen])
        assert settle_s > 0.05
        assert np.any((f2 > 20) & (f2 < 100)), "F2 jumped to its setpoint instead of rising"
        truth = sim_rig.truth()
        theta = np.array(truth["theta_deg"])
        assert theta[0] > 20 and theta[1] > 20, "positive pressure bends inward"
        assert theta[2] < -10, "suction bends outward"
        assert truth["palm_deg"][1] > 5
        stats = rig.link_stats()
        assert stats["errors"] == {}
        assert stats["transactions"] >= 2 * len(seen)
        assert stats["latency_ms"]["p50"] > 0
        assert rig.read_status().pump_on
        # the runner's control cycle: read, then write
        sample = rig.read_pressures()
        rig.write_setpoints(STEP)
        assert sample.kpa.shape == (9,) and np.all(np.abs(sample.kpa - STEP) < 2.0)
        # the camera trigger: a pulse on coil 3 that drops by itself
        assert rig.trigger is not None
        rig.trigger.pulse()
        assert wait_until(lambda: sim_rig.control.device()["trigger_pulses"] == 1, 2.0)
        coil = rig.config.trigger.coil
        assert wait_until(lambda: rig.link.read_coils(coil, 1) == [False], 2.0)
    finally:
        rig.close()
    assert wait_until(lambda: sim_rig.truth()["vented"], 2.0), "close() vents"


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["modbus-rtu", "modbus-rtu-tcp", "ascii-serial"])
def test_rtu_on_a_pty_rtu_over_tcp_and_the_valve_board(kind: str) -> None:
    with SimRig(
        rtu_pty=kind == "modbus-rtu", rtu_tcp=kind == "modbus-rtu-tcp", board_pty=kind == "ascii-serial"
    ) as sim:
        config = sim.rig_config(kind)
        if kind == "modbus-rtu":
            config = hal.with_transport(config, timeout_s=0.2)  # the pty bridge and serial polling add ms
        rig = hal.open_rig(config)
        try:
            rig.vent(False)
            target = np.array([50.0, 0, 0, 0, 0, -30.0, 0, 0, 25.0])
            _settle(rig, target)
            assert sim.control.device()["watchdog_ms"] == 500, "armed on connect"
            truth = np.array(sim.truth()["pressure_kpa"])
            assert np.all(np.abs(truth - target) < 2.5)
            assert rig.link_stats()["ok"] > 0
        finally:
            rig.close()


@pytest.mark.timeout(30)
@pytest.mark.skipif(shutil.which("mbpoll") is None, reason="mbpoll not installed (.ci/run installs it)")
def test_mbpoll_reads_inputs_and_writes_a_setpoint(sim_rig: SimRig) -> None:
    host, port = sim_rig.address()
    base = ["mbpoll", "-m", "tcp", "-p", str(port), "-a", "1", "-1", "-0"]

    def mb(*args: str, values: tuple[str, ...] = ()) -> str:
        out = subprocess.run([*base, *args, host, *values], capture_output=True, text=True, timeout=10)
        assert out.returncode == 0, out.stdout + out.stderr
        return out.stdout

    def inputs() -> dict[int, int]:
        text = mb("-t", "3", "-r", "0", "-c", "9")
        values = {}
        for line in text.splitlines():
            if line.startswith("["):
                ref, value = line.split(":")
                values[int(ref.strip("[]"))] = int(value.split()[0])
        return values

    assert sorted(inputs()) == list(range(9))
    mb("-t", "4", "-r", "0", values=("900",))  # F1 setpoint 90.0 kPa (int16, 0.1 kPa)
    # F1 follows the setpoint mbpoll wrote (no HAL involved)
    assert wait_until(lambda: abs(inputs()[0] - 900) < 20, 5.0, poll_s=0.05), inputs()
    assert abs(sim_rig.truth()["pressure_kpa"][0] - 90.0) < 2.0


@pytest.mark.timeout(60)
def test_server_killed_is_reported_fast_and_the_link_reconnects_with_backoff() -> None:
    sim = SimRig().start()
    _, port = sim.address()
    config = sim.rig_config()
    rig = hal.open_rig(config)
    try:
        rig.read_pressures()
        sim.stop(signal.SIGKILL)
        t_kill = time.monotonic()
        with pytest.raises(hal.LinkLost):
            while True:
                rig.read_pressures()
        detected_s = time.monotonic() - t_kill
        t = config.transport
        assert detected_s <= min(t.timeout_s * (t.retries + 1), 0.2) + 0.02, detected_s
        stats = rig.link_stats()
        assert stats["state"] == "down" and stats["losses"] == 1
        # while it is away: calls fail fast, and reconnection attempts are spaced by the backoff
        failures = 0
        t_away = time.monotonic()
        while time.monotonic() - t_away < 0.6:
            with pytest.raises(hal.LinkLost):
                rig.read_pressures()
            failures += 1
        attempts = rig.link_stats()["reconnect_times_ns"]
        assert failures > 2 * len(attempts), "no reconnect storm: most calls do not touch the network"
        gaps = np.diff(attempts) / 1e9
        # the k-th gap waits at least the backoff delay then in force: initial · 2^(k+1), capped
        expected = np.minimum(t.backoff_initial_s * 2.0 ** (np.arange(len(gaps)) + 1), t.backoff_max_s)
        assert len(gaps) >= 2 and np.all(gaps >= expected * 0.95), (gaps, expected)
        # the server comes back on the same port: the link reconnects by itself
        sim2 = SimRig(port=port).start()
        try:
            assert wait_until(lambda: _reads(rig), 5.0)
            stats = rig.link_stats()
            assert stats["state"] == "up" and stats["connects"] == 2
            assert sim2.control.device()["watchdog_ms"] == 500, "re-armed on reconnect"
        finally:
            rig.close()
            sim2.stop()
    finally:
        sim.stop()


def _reads(rig) -> bool:
    try:
        rig.read_pressures()
        return True
    except hal.LinkLost:
        return False


CONTROLLER = """
import sys, time, numpy as np, hal
config = hal.with_transport(hal.load_rig(sys.argv[1]), port=int(sys.argv[2]))
rig = hal.open_rig(config)
rig.vent(False)
target = np.zeros(9); target[:2] = 100.0
while True:
    rig.write_setpoints(target)
    if rig.read_pressures().kpa[0] > 95:
        print("up", flush=True)
    time.sleep(0.01)
"""


@pytest.mark.timeout(60)
def test_controller_killed_the_sim_vents_within_its_watchdog_time(sim_rig: SimRig, tmp_path) -> None:
    _, port = sim_rig.address()
    script = tmp_path / "controller.py"
    script.write_text(CONTROLLER)
    import sys

    proc = subprocess.Popen(
        [sys.executable, str(script), str(sim_rig.rig_path), str(port)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "up"
        proc.kill()  # SIGKILL: no close(), no vent from the controller
        t_kill = time.monotonic_ns()
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout:
            proc.stdout.close()
    watchdog_ms = sim_rig.rig_config().watchdog.timeout_ms
    assert wait_until(lambda: sim_rig.control.device()["tripped"], watchdog_ms / 1e3 + 1.0)
    dev = sim_rig.control.device()
    assert dev["trip_ns"] - t_kill <= watchdog_ms * 1e6 + 20e6, "vented within the watchdog time"
    assert dev["trip_ns"] - dev["last_write_ns"] == pytest.approx(watchdog_ms * 1e6, abs=1e6)
    assert wait_until(lambda: sim_rig.truth()["pressure_kpa"][0] < 5.0, 1.0)
    # latched: a new controller sees the status bit, writes are ignored until coil 2 clears it
    rig = hal.open_rig(sim_rig.rig_config())
    try:
        assert rig.read_status().watchdog_tripped
        rig.vent(False)
        end = time.monotonic() + 0.2  # long enough for a wrongly unlatched valve to fill
        while time.monotonic() < end:
            rig.write_setpoints(np.full(len(CHANNELS), 50.0))
            assert rig.read_pressures().kpa[0] < 5.0
        rig.clear_trip()
        assert not rig.read_status().watchdog_tripped
        _settle(rig, np.full(len(CHANNELS), 50.0))
    finally:
        rig.close()


@pytest.mark.timeout(30)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sim_shuts_down_cleanly_on_sigterm_and_sigint(sig: int) -> None:
    sim = SimRig(board_pty=True, rtu_pty=True).start()
    host, port = sim.address()
    code = sim.stop(sig)
    assert code == 0, sim.lines
    assert "stopped: vented" in sim.lines
    import socket

    with pytest.raises(OSError):
        socket.create_connection((host, port), timeout=0.5).close()
