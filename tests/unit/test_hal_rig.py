"""The rig written once (hal.rig.DeviceRig) over a recording backend: what it sends, in which order."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

import hal
from hal.config import StatusBits
from hal.rig import DeviceRig, PlainValues
from hal.stats import LinkStats

SIM = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml"


class Recorder:
    """A backend that records every call; ``fail`` names the calls that raise LinkLost."""

    status_bits = StatusBits(register=100, watchdog_tripped=0, relief_open=1, pump_on=2)

    def __init__(self, fail: tuple[str, ...] = ()) -> None:
        self.calls: list[tuple] = []
        self.fail = fail
        self.codec = PlainValues()
        self.stats = LinkStats("recorder")
        self.clock = time.monotonic_ns
        self.on_connect: list = []

    def _do(self, *call: object) -> None:
        self.calls.append(call)
        if call[0] in self.fail:
            raise hal.LinkLost(f"recorder: {call[0]} failed", "connection")

    def open(self) -> None:
        for hook in self.on_connect:
            hook()

    def close(self) -> None:
        self.calls.append(("close",))

    def call(self, fn):
        return fn()

    def read_pressures(self):
        return [1.0] * 9

    def write_setpoints(self, raw) -> None:
        self._do("set", tuple(raw))

    def write_watchdog(self, timeout_ms: int) -> None:
        self._do("wdog", timeout_ms)

    def set_pump(self, on: bool) -> None:
        self._do("pump", on)

    def set_vent(self, on: bool) -> None:
        self._do("vent", on)

    def clear_trip(self) -> None:
        self._do("clear")

    def read_status_word(self) -> int:
        return 0b101

    def pulse(self, width_ms: float) -> None:
        self._do("pulse", width_ms)


def test_connect_arms_the_watchdog_and_status_is_decoded_by_meaning() -> None:
    backend = Recorder()
    rig = DeviceRig(hal.load_rig(SIM), backend).connect()
    assert backend.calls == [("wdog", 500)]
    status = rig.read_status()
    assert status.watchdog_tripped and not status.relief_open and status.pump_on and status.raw == 5
    assert np.array_equal(rig.read_pressures().kpa, np.ones(9))
    rig.trigger.pulse()
    assert backend.calls[-1] == ("pulse", 5.0)
    with pytest.raises(hal.HalError, match=r"outside 0\.\.65535"):
        rig.arm_watchdog(70000)


def test_close_vents_then_disarms_the_watchdog_and_switches_the_pump_off() -> None:
    backend = Recorder()
    DeviceRig(hal.load_rig(SIM), backend).close()
    assert backend.calls == [("vent", True), ("set", (0.0,) * 9), ("wdog", 0), ("pump", False), ("close",)]


def test_a_close_whose_vent_fails_on_every_path_leaves_the_watchdog_armed() -> None:
    backend = Recorder(fail=("vent", "set"))
    DeviceRig(hal.load_rig(SIM), backend).close()
    assert backend.calls == [("vent", True), ("set", (0.0,) * 9), ("pump", False), ("close",)]


def test_a_vent_tries_every_path_and_fails_only_when_all_fail() -> None:
    backend = Recorder(fail=("vent",))
    rig = DeviceRig(hal.load_rig(SIM), backend)
    rig.vent()  # the vent output refused, setpoints 0 got through: the hand drains
    assert backend.calls == [("vent", True), ("set", (0.0,) * 9)]
    backend.fail = ("set",)
    rig.vent()
    assert backend.calls[-2:] == [("vent", True), ("set", (0.0,) * 9)]
    backend.fail = ("vent", "set")
    with pytest.raises(hal.LinkLost, match="vent failed"):
        rig.vent()


def test_a_withheld_watchdog_is_neither_fed_nor_armed_by_a_reconnection() -> None:
    backend = Recorder()
    rig = DeviceRig(hal.load_rig(SIM), backend).connect()
    rig.withhold_watchdog()
    rig.feed_watchdog()
    backend.open()  # a reconnection runs the on-connect hooks
    assert backend.calls == [("wdog", 500)]
    rig.resume_watchdog()
    rig.feed_watchdog()
    assert backend.calls == [("wdog", 500), ("wdog", 500)]


def test_status_that_comes_with_the_reading_is_in_the_sample() -> None:
    backend = Recorder()
    rig = DeviceRig(hal.load_rig(SIM), backend)
    assert rig.read_pressures().status is None
    backend.pressure_status = 0b001
    status = rig.read_pressures().status
    assert status is not None and status.watchdog_tripped and not status.pump_on
