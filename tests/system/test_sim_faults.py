"""Faults switched on in a running ``softhand sim`` (another process) are seen, classified and counted."""

from __future__ import annotations

import time

import numpy as np
import pytest

import hal
from sim.app import wait_until
from tests.system.simrig import LOADED_HOST_S, SimRig


@pytest.fixture(scope="module")
def sim():
    with SimRig(rtu_pty=True, board_pty=True) as s:
        yield s


def _open(sim: SimRig, kind: str):
    config = sim.rig_config(kind)
    if kind == "modbus-rtu":
        # the pty bridge and pymodbus' 1 ms serial polling, on a loaded 2-core machine
        config = hal.with_transport(config, timeout_s=0.2)
    rig = hal.open_rig(config)
    rig.clear_trip()  # a rig that lost its link mid-test leaves the watchdog to trip
    rig.vent(False)
    rig.set_pump(True)  # an earlier test's rig closed and switched it off
    return rig


def _errors(rig) -> dict[str, int]:
    return dict(rig.link_stats()["errors"])


LINK_CASES = [
    # fault, parameters, the error kind it must be counted as
    ("no_reply", {}, "timeout"),
    ("late_reply", {"delay_s": 0.4}, "timeout"),
    ("corrupt_frame", {}, "bad_frame"),
    ("truncated_frame", {}, "bad_frame"),
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["modbus-tcp", "modbus-rtu", "ascii-serial"])
def test_each_link_fault_is_seen_classified_and_counted(sim: SimRig, kind: str) -> None:
    rig = _open(sim, kind)
    try:
        for name, params, counted_as in LINK_CASES:
            sim.control.clear()
            rig.read_pressures()  # a clean transaction first
            before = _errors(rig)
            applied = sim.control.faults()["applied"].get(name, 0)
            sim.control.fault(name, count=1, **params)
            sample = rig.read_pressures()  # one attempt is spoiled, the retry succeeds
            assert sample.kpa.shape == (9,)
            after = _errors(rig)
            assert after.get(counted_as, 0) > before.get(counted_as, 0), (name, before, after)
            assert sim.control.faults()["applied"][name] == applied + 1
            if name == "late_reply":
                # keep working while the late reply arrives: it must be dropped, not break later requests
                end = time.monotonic() + params["delay_s"] + 0.05
                while time.monotonic() < end:
                    assert rig.read_pressures().kpa.shape == (9,)
        # an exception reply is not retried: the device answered
        sim.control.fault("exception_reply", count=1, code=4)
        with pytest.raises(hal.DeviceException) as err:
            rig.read_pressures()
        assert err.value.code == 4 and err.value.kind == "exception"
        stats = rig.link_stats()
        assert stats["errors"]["exception"] >= 1 and stats["exception_codes"].get("4", 0) >= 1
        # and the link is still up
        rig.read_pressures()
        assert rig.link_stats()["state"] == "up"
    finally:
        sim.control.clear()
        rig.close()


@pytest.mark.timeout(30)
def test_a_device_that_stops_answering_is_reported_within_timeout_times_attempts(sim: SimRig) -> None:
    rig = _open(sim, "modbus-tcp")
    try:
        rig.read_pressures()
        sim.control.fault("no_reply")
        t0 = time.monotonic()
        with pytest.raises(hal.LinkLost) as err:
            rig.read_pressures()
        elapsed = time.monotonic() - t0
        t = rig.config.transport
        assert err.value.kind == "timeout"
        # every attempt waited its timeout, and no more than a loaded host's scheduling on top
        assert elapsed <= t.timeout_s * (t.retries + 1) + 0.03 + LOADED_HOST_S, elapsed
        assert rig.link_stats()["errors"]["timeout"] >= t.retries + 1
        sim.control.clear("no_reply")
        assert wait_until(lambda: _reads(rig), 5.0)
    finally:
        sim.control.clear()
        rig.close()


def _reads(rig) -> bool:
    try:
        rig.read_pressures()
        return True
    except hal.LinkLost:
        return False


@pytest.mark.timeout(60)
def test_plant_faults_stuck_sensor_leak_and_pump_failure(sim: SimRig) -> None:
    rig = _open(sim, "modbus-tcp")
    try:
        target = np.zeros(9)
        target[:3] = 80.0

        last: list[np.ndarray] = []

        def settle(pred, timeout_s: float = 3.0) -> bool:
            def step() -> bool:
                rig.write_setpoints(target)
                last[:] = [rig.read_pressures().kpa]
                return pred(last[0])

            return wait_until(step, timeout_s)

        assert settle(lambda kpa: np.all(np.abs(kpa[:3] - 80) < 2))
        # stuck sensor: F1's reading freezes while the true pressure moves
        sim.control.fault("stuck_sensor", channel="F1")
        frozen = rig.read_pressures().kpa[0]
        target[0] = 20.0

        def true_f1_low() -> bool:
            rig.write_setpoints(target)
            return sim.truth()["pressure_kpa"][0] < 25

        assert wait_until(true_f1_low, 3.0)
        assert rig.read_pressures().kpa[0] == frozen
        assert not rig.read_status().watchdog_tripped
        sim.control.clear("stuck_sensor")
        assert settle(lambda kpa: abs(kpa[0] - 20) < 2)
        # leak on F2: the valve cannot keep up, F2 settles well below F3
        sim.control.fault("leak", channel="F2")
        assert settle(lambda kpa: kpa[2] - kpa[1] > 3.0), (last, sim.control.faults(), sim.control.device())
        sim.control.clear("leak")
        # pump failure: nothing to fill from; the status bit says so
        sim.control.fault("pump_failure")
        target[:] = 0.0
        target[3] = 100.0
        # for as long as a healthy channel would need to get most of the way, it stays near 0
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            rig.write_setpoints(target)
            assert rig.read_pressures().kpa[3] < 5.0
        assert not rig.read_status().pump_on
        sim.control.clear("pump_failure")
        assert settle(lambda kpa: abs(kpa[3] - 100) < 2)
        assert rig.read_status().pump_on
    finally:
        sim.control.clear()
        rig.close()


@pytest.mark.timeout(30)
def test_control_channel_rejects_bad_requests_with_a_reason(sim: SimRig) -> None:
    with pytest.raises(hal.HalError, match="unknown fault"):
        sim.control.fault("gremlins")
    with pytest.raises(hal.HalError, match="channel must be one of"):
        sim.control.fault("leak", channel="F9")
    with pytest.raises(hal.HalError, match="unknown command"):
        sim.control.request("explode")
    truth = sim.truth()
    assert len(truth["pressure_kpa"]) == 9 and len(truth["theta_deg"]) == 6
    assert abs(truth["t_ns"] - time.monotonic_ns()) < 1e9, "truth is stamped on the shared monotonic clock"


@pytest.mark.timeout(60)
def test_sim_camera_renders_the_plant_truth_and_takes_faults_through_the_control_channel() -> None:
    import json
    import urllib.request

    with SimRig(camera=True, camera_port=0, fps=10) as s:
        camera_lines = [ln for ln in s.lines if ln.startswith("camera: ")]
        assert len(camera_lines) == 1, s.lines
        assert "camera" in s.endpoints, f"the simulated camera did not start: {camera_lines[0]}"
        url = s.endpoints["camera"]
        assert url.startswith("http://127.0.0.1:") and url.endswith("/stream.mjpg")
        base = url.rsplit("/", 1)[0]
        rig = _open(s, "modbus-tcp")
        try:
            target = np.zeros(9)
            target[0] = 120.0
            assert wait_until(lambda: (rig.write_setpoints(target), s.truth()["theta_deg"][0] > 60)[1], 5.0)

            def camera_truth() -> dict:
                with urllib.request.urlopen(f"{base}/truth/latest", timeout=5) as r:
                    return json.loads(r.read())

            # the camera renders the plant's pose: its ground truth follows the plant's
            assert wait_until(
                lambda: (rig.write_setpoints(target), camera_truth()["angles_deg"]["F1_theta_deg"] > 60)[1],
                5.0,
            )
            with urllib.request.urlopen(f"{base}/frame.jpg", timeout=5) as r:
                assert r.read(2) == b"\xff\xd8"
            # camera faults go through the control channel to the camera: frozen stops new frames
            s.control.fault("camera_frozen")
            frozen_at = camera_truth()["frame"]
            assert not wait_until(lambda: camera_truth()["frame"] > frozen_at + 1, 0.6, poll_s=0.05)
            s.control.clear("camera_frozen")
            assert wait_until(lambda: camera_truth()["frame"] > frozen_at + 1, 3.0, poll_s=0.05)
        finally:
            rig.close()


@pytest.mark.timeout(30)
def test_the_board_rejects_and_counts_garbage_lines(sim: SimRig) -> None:
    import serial

    from hal.board_protocol import frame, parse

    with serial.serial_for_url(sim.endpoints["serial-board"], baudrate=115200, timeout=1.0) as port:
        before = sim.control.device()["board_rejected"]
        port.write(b"\x00\xffnot a command\n")
        seq, words = parse(port.readline())
        assert (seq, words[:2]) == (0, ["ERR", "1"])
        port.write(frame(9, "FLY"))
        assert parse(port.readline()) == (9, ["ERR", "2", "unknown-command"])
        port.write(frame(10, "PING"))
        assert parse(port.readline())[1][0] == "PONG"
        assert sim.control.device()["board_rejected"] == before + 1
