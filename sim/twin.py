"""The simulated rig in-process: the same roles as a Modbus rig, no sockets (for unit tests).

    rig = SimulatedRig(hal.load_rig("examples/rigs/sim.toml"), clock=clock)   # clock: monotonic ns
    rig.write_setpoints(np.full(9, 50.0)); clock.advance(0.3); rig.read_pressures()

With the default clock it runs in real time; with :class:`ManualClock` a test steps time itself and
gets the same numbers on every run.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hal.config import RigConfig
from hal.errors import HalError
from hal.limits import check_setpoints
from hal.roles import PressureSample, RigStatus
from hal.stats import LinkStats
from kinematics.model import HandConfig
from sim.device import SimRigDevice
from sim.faults import FaultBoard
from sim.plant import TrueState


class ManualClock:
    """A monotonic-ns clock that moves only when told to."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = t_ns

    def __call__(self) -> int:
        return self.t_ns

    def advance(self, seconds: float) -> None:
        self.t_ns += round(seconds * 1e9)


class _Trigger:
    def __init__(self, rig: SimulatedRig) -> None:
        self.rig = rig

    def pulse(self, duration_ms: float | None = None) -> None:
        with self.rig._lock:
            self.rig.device.pulse_trigger()


class SimulatedRig:
    """Satisfies :class:`hal.roles.Rig` on a :class:`SimRigDevice` in this process.

    The watchdog is armed at construction, as a connected Modbus rig arms it on connect. Link faults do
    not apply (there is no link); plant faults do, through :attr:`faults`.
    """

    def __init__(
        self,
        config: RigConfig,
        seed: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
        faults: FaultBoard | None = None,
    ) -> None:
        self.config = config
        self.device = SimRigDevice(config, seed=seed, clock=clock, faults=faults)
        self.faults = self.device.faults
        self._lock = threading.Lock()
        self._stats = LinkStats("in-process simulated rig")
        self._stats.record_state("up")
        self._watchdog_ms = config.watchdog.timeout_ms
        self.trigger = _Trigger(self) if config.trigger is not None else None
        self._closed = False
        self.arm_watchdog()

    def connect(self) -> SimulatedRig:
        return self

    def _op(self, fn: Callable[[], Any]) -> Any:
        if self._closed:
            raise HalError("the simulated rig is closed")
        t0 = time.perf_counter()
        with self._lock:
            self.device.sync()
            out = fn()
        self._stats.record_ok(time.perf_counter() - t0, 1)
        return out

    def read_pressures(self) -> PressureSample:
        return self._op(lambda: PressureSample(self.device.plant.t_ns, self.device.plant.measured.copy()))

    def write_setpoints(self, kpa: np.ndarray) -> None:
        values = check_setpoints(self.config, kpa)
        self._op(lambda: self.device.set_setpoints(values))

    def exchange(self, kpa: np.ndarray) -> PressureSample:
        values = check_setpoints(self.config, kpa)

        def cycle() -> PressureSample:
            self.device.set_setpoints(values)
            return PressureSample(self.device.plant.t_ns, self.device.plant.measured.copy())

        return self._op(cycle)

    def set_pump(self, on: bool) -> None:
        self._op(lambda: self.device.set_pump(on))

    def vent(self, on: bool = True) -> None:
        self._op(lambda: self.device.set_vent(on))

    def arm_watchdog(self, timeout_ms: int | None = None) -> None:
        if timeout_ms is not None:
            self._watchdog_ms = int(timeout_ms)
        self._op(lambda: self.device.set_watchdog(self._watchdog_ms))

    def feed_watchdog(self) -> None:
        self.arm_watchdog()

    def read_status(self) -> RigStatus:
        word = self._op(self.device.status_word)
        s = self.config.status
        return RigStatus(
            bool(word >> s.watchdog_tripped & 1),
            bool(word >> s.relief_open & 1),
            bool(word >> s.pump_on & 1),
            word,
        )

    def clear_trip(self) -> None:
        self._op(self.device.clear_trip)

    def link_stats(self) -> dict[str, Any]:
        return self._stats.snapshot()

    def truth(self) -> TrueState:
        """The plant's true state now."""
        with self._lock:
            return self.device.sync()

    def hand_config(self) -> tuple[int, HandConfig]:
        """``(t_ns, HandConfig)`` now: the pose source for a simulated camera."""
        state = self.truth()
        return state.t_ns, state.hand_config()

    def close(self) -> None:
        if not self._closed:
            self.vent(True)
            self._closed = True
