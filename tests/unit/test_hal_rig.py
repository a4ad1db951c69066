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
    assert backend.calls == [("vent", True), ("wdog", 0), ("pump", False), ("close",)]


def test_a_close_whose_vent_fails_leaves_the_watchdog_armed() -> None:
    backend = Recorder(fail=("vent",))
    DeviceRig(hal.load_rig(SIM), backend).close()
    assert backend.calls == [("vent", True), ("pump", False), ("close",)]
