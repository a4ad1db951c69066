"""The interlocks below the trial layer, checked every control cycle.

:class:`SafetyMonitor` shapes commands (clamped to each channel's ``[p_min, p_max]``, slew-limited to
``max_slew_kpa_s``) and checks measurements: a pressure beyond a limit by more than ``margin_kpa``, no
valid reading for ``sensor_timeout_s``, a lost link. A failed check returns the reason; the runner then
vents every channel in the same cycle and latches FAULT. The loop watchdog (:class:`LoopWatchdog`) vents
from its own thread when the control loop stops cycling.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kinematics.names import CHANNELS


@dataclass(frozen=True)
class Trip:
    """Why the interlock tripped; ``channel`` when one channel caused it."""

    reason: str
    channel: str | None = None


class SafetyMonitor:
    """Limits (9,) kPa from a :class:`hal.RigConfig`; ``margin_kpa`` is how far a measured pressure may
    pass a limit (sensor noise, overshoot) before it counts as over- or under-pressure."""

    def __init__(self, rig, margin_kpa: float = 5.0, sensor_timeout_s: float | None = None) -> None:
        self.p_min = np.array(rig.p_min_kpa, dtype=float)
        self.p_max = np.array(rig.p_max_kpa, dtype=float)
        self.slew = np.array(rig.max_slew_kpa_s, dtype=float)
        self.margin_kpa = float(margin_kpa)
        self.sensor_timeout_ns = int((sensor_timeout_s or rig.sensor_timeout_s) * 1e9)
        self.last_valid_ns: int | None = None

    def shape(self, target: np.ndarray, previous: np.ndarray, dt: float) -> np.ndarray:
        """The command (9,) kPa for this cycle: ``target`` clamped to the limits, at most ``slew·dt`` away
        from ``previous``."""
        clamped = np.clip(target, self.p_min, self.p_max)
        step = self.slew * max(dt, 0.0)
        return np.clip(clamped, previous - step, previous + step)

    def reading(self, t_ns: int, kpa: np.ndarray | None) -> Trip | None:
        """Check one reading (``None`` when the read failed). Returns the trip, if any."""
        if kpa is not None and np.all(np.isfinite(kpa)):
            self.last_valid_ns = t_ns
            over = kpa > self.p_max + self.margin_kpa
            under = kpa < self.p_min - self.margin_kpa
            if over.any():
                i = int(np.argmax(kpa - self.p_max))
                return Trip(
                    f"over-pressure on {CHANNELS[i]}: {kpa[i]:.1f} kPa > limit {self.p_max[i]:g} kPa "
                    f"(+{self.margin_kpa:g} margin)",
                    CHANNELS[i],
                )
            if under.any():
                i = int(np.argmax(self.p_min - kpa))
                return Trip(
                    f"under-pressure on {CHANNELS[i]}: {kpa[i]:.1f} kPa < limit {self.p_min[i]:g} kPa "
                    f"(-{self.margin_kpa:g} margin)",
                    CHANNELS[i],
                )
            return None
        if self.last_valid_ns is None:
            self.last_valid_ns = t_ns
        if t_ns - self.last_valid_ns > self.sensor_timeout_ns:
            return Trip(
                f"sensor timeout: no valid pressure reading for {self.sensor_timeout_ns / 1e6:.0f} ms"
            )
        return None


class LoopWatchdog:
    """Calls ``on_stall(seconds)`` once when :meth:`kick` has not been called for ``timeout_s``.

    The control loop kicks it every cycle; a loop stuck in a call (a hung driver, a deadlock) is then
    caught from outside it, and the handler vents the rig.
    """

    def __init__(self, timeout_s: float, on_stall: Callable[[float], None]) -> None:
        self.timeout_s = float(timeout_s)
        self.on_stall = on_stall
        self._last = time.monotonic()
        self._stop = threading.Event()
        self._fired = False
        self._thread = threading.Thread(target=self._run, name="controller-loop-watchdog", daemon=True)

    def start(self) -> None:
        self._last = time.monotonic()
        self._thread.start()

    def kick(self) -> None:
        self._last = time.monotonic()
        self._fired = False

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(2.0)

    def _run(self) -> None:
        period = min(0.05, self.timeout_s / 4)
        while not self._stop.wait(period):
            stalled = time.monotonic() - self._last
            if stalled > self.timeout_s and not self._fired:
                self._fired = True
                self.on_stall(stalled)
