"""The simulated rig in-process: the same roles as a Modbus rig, no sockets (for unit tests).

    rig = SimulatedRig(hal.load_rig("examples/rigs/sim.toml"), clock=clock)   # clock: monotonic ns
    rig.write_setpoints(np.full(9, 50.0)); clock.advance(0.3); rig.read_pressures()

With the default clock it runs in real time; with :class:`ManualClock` a test steps time itself and
gets the same numbers on every run. The rig's logic is :class:`hal.rig.DeviceRig`'s; only the backend
(:class:`TwinBackend`, the device called under a lock) is the simulator's.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from hal.config import RigConfig
from hal.errors import HalError
from hal.rig import DeviceRig, PlainValues
from hal.stats import LinkStats
from kinematics.model import HandConfig
from sim.device import SimRigDevice
from sim.faults import FaultBoard
from sim.plant import TrueState

T = TypeVar("T")


class ManualClock:
    """A monotonic-ns clock that moves only when told to."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = t_ns

    def __call__(self) -> int:
        return self.t_ns

    def advance(self, seconds: float) -> None:
        self.t_ns += round(seconds * 1e9)


class TwinBackend:
    """A :class:`hal.rig.RigBackend` on a :class:`SimRigDevice` in this process: every call syncs the
    plant to the clock under one lock and counts as one transaction. Link faults do not apply (there is
    no link); plant faults do."""

    def __init__(self, device: SimRigDevice, clock: Callable[[], int]) -> None:
        self.device = device
        self.clock = clock
        self.codec = PlainValues()
        self.status_bits = device.config.status
        self.stats = LinkStats("in-process simulated rig")
        self.on_connect: list[Callable[[], None]] = []
        self.lock = threading.Lock()
        self._open = False
        self._closed = False
        self.pressure_status: int | None = None  # the status word read with the pressures

    def open(self) -> None:
        if self._open:
            return
        self.stats.record_state("up")
        self._open = True
        for hook in self.on_connect:
            self.call(hook)

    def close(self) -> None:
        self._closed = True

    def call(self, fn: Callable[[], T]) -> T:
        if self._closed:
            raise HalError("the simulated rig is closed")
        t0 = time.perf_counter()
        with self.lock:
            self.device.sync()
            out = fn()
        self.stats.record_ok(time.perf_counter() - t0, 1)
        return out

    def read_pressures(self) -> np.ndarray:
        self.pressure_status = self.device.status_word()
        return self.device.plant.measured

    def write_setpoints(self, raw: np.ndarray) -> None:
        self.device.set_setpoints(raw)

    def write_watchdog(self, timeout_ms: int) -> None:
        self.device.set_watchdog(timeout_ms)

    def set_pump(self, on: bool) -> None:
        self.device.set_pump(on)

    def set_vent(self, on: bool) -> None:
        self.device.set_vent(on)

    def clear_trip(self) -> None:
        self.device.clear_trip()

    def read_status_word(self) -> int:
        return self.device.status_word()

    def pulse(self, width_ms: float) -> None:
        self.device.pulse_trigger()


class SimulatedRig(DeviceRig):
    """Satisfies :class:`hal.roles.Rig` on a :class:`SimRigDevice` in this process.

    Connected and its watchdog armed at construction, as a connected Modbus rig arms it on connect.
    Plant faults apply through :attr:`faults`.
    """

    def __init__(
        self,
        config: RigConfig,
        seed: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
        faults: FaultBoard | None = None,
    ) -> None:
        self.device = SimRigDevice(config, seed=seed, clock=clock, faults=faults)
        self.faults = self.device.faults
        self._twin = TwinBackend(self.device, clock)
        super().__init__(config, self._twin)
        self.connect()

    def truth(self) -> TrueState:
        """The plant's true state now."""
        with self._twin.lock:
            return self.device.sync()

    def hand_config(self) -> tuple[int, HandConfig]:
        """``(t_ns, HandConfig)`` now: the pose source for a simulated camera."""
        state = self.truth()
        return state.t_ns, state.hand_config()
