"""Frame–pressure pairing: the recent control samples, interpolated at a camera frame's timestamp.

Every cycle the runner appends ``(t_ns, setpoints (9,), pressures (9,))``; a frame stamped ``t_ns`` on the
same clock (``time.monotonic_ns``) gets the commanded and measured pressures linearly interpolated between
the two cycles around it. A frame older than the history or newer than the last sample by more than
``max_extrapolation_s`` gets NaN (no made-up number).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from kinematics.names import CHANNELS


class SampleHistory:
    """A ring buffer of the last ``capacity`` control samples; thread-safe."""

    def __init__(self, capacity: int = 4096, max_extrapolation_s: float = 0.05) -> None:
        n = len(CHANNELS)
        self.capacity = capacity
        self.max_extrapolation_ns = int(max_extrapolation_s * 1e9)
        self._t = np.zeros(capacity, dtype=np.int64)
        self._sp = np.zeros((capacity, n))
        self._p = np.zeros((capacity, n))
        self._count = 0
        self._lock = threading.Lock()
        self._grown = threading.Condition(self._lock)  # notified by every append

    def append(self, t_ns: int, setpoints: np.ndarray, pressures: np.ndarray) -> None:
        with self._lock:
            k = self._count % self.capacity
            self._t[k] = t_ns
            self._sp[k] = setpoints
            self._p[k] = pressures
            self._count += 1
            self._grown.notify_all()

    def wait_covered(self, t_ns: int, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s``) until a sample at or after ``t_ns`` is in the history, so that
        :meth:`at` interpolates there instead of holding the last sample; True when it is. For the
        threads beside the control loop (a frame that arrived between two cycles), never the loop."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._count == 0 or self._t[(self._count - 1) % self.capacity] < t_ns:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._grown.wait(left)
            return True

    @property
    def channels(self) -> int:
        return self._sp.shape[1]

    def clear(self) -> None:
        with self._lock:
            self._count = 0

    def _ordered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = min(self._count, self.capacity)
        if self._count <= self.capacity:
            return self._t[:n].copy(), self._sp[:n].copy(), self._p[:n].copy()
        k = self._count % self.capacity
        idx = np.r_[k : self.capacity, 0:k]
        return self._t[idx], self._sp[idx], self._p[idx]

    def at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """(setpoints (9,), pressures (9,)) kPa at ``t_ns``; NaN outside the history."""
        nan = np.full(len(CHANNELS), np.nan)
        with self._lock:
            t, sp, p = self._ordered()
        if len(t) == 0 or t_ns < t[0] or t_ns > t[-1] + self.max_extrapolation_ns:
            return nan, nan.copy()
        if t_ns >= t[-1]:
            return sp[-1].copy(), p[-1].copy()
        x = (t - t[0]).astype(float)
        xq = float(t_ns - t[0])
        spq = np.array([np.interp(xq, x, sp[:, i]) for i in range(sp.shape[1])])
        pq = np.array([np.interp(xq, x, p[:, i]) for i in range(p.shape[1])])
        return spq, pq
