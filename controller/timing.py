"""How well the control loop keeps its schedule: cycle rate, lateness against the absolute schedule,
cycles skipped after an overrun, the worst gap between two cycles. Times are ``time.monotonic_ns()``;
figures in Hz and ms."""

from __future__ import annotations

import collections
from typing import Any

import numpy as np

#: A cycle that starts more than this far from its scheduled time counts as late.
LATE_NS = 1_000_000


class LoopTiming:
    """Counts kept by the loop thread; :meth:`reset` at each trial's start (the cycle rate spans trials)."""

    def __init__(self, window: int = 200) -> None:
        self._cycle_times: collections.deque[int] = collections.deque(maxlen=window)
        self.lateness_ns: list[int] = []
        self.late = 0
        self.overruns = 0
        self.worst_gap_ns = 0
        self._previous_ns: int | None = None

    def reset(self) -> None:
        self.lateness_ns = []
        self.late = 0
        self.overruns = 0
        self.worst_gap_ns = 0
        self._previous_ns = None

    def started(self, now_ns: int, lateness_ns: int, in_trial: bool) -> None:
        """A cycle started at ``now_ns``, ``lateness_ns`` after its scheduled time; the lateness and the
        gap since the previous cycle count only ``in_trial`` (running or paused)."""
        if in_trial:
            self.lateness_ns.append(lateness_ns)
            if abs(lateness_ns) > LATE_NS:
                self.late += 1
            if self._previous_ns is not None:
                self.worst_gap_ns = max(self.worst_gap_ns, now_ns - self._previous_ns)
            self._previous_ns = now_ns
        self._cycle_times.append(now_ns)

    def cycle_rate_hz(self) -> float:
        """Over the last ``window`` cycles (0 before there are three)."""
        times = list(self._cycle_times)
        return (len(times) - 1) / ((times[-1] - times[0]) / 1e9) if len(times) > 2 else 0.0

    def lateness_stats(self) -> dict[str, Any]:
        """This trial's ``late_cycles``, ``overruns`` (cycles skipped), ``within_1ms`` (fraction),
        ``lateness_p99_ms`` and ``worst_gap_ms`` (the longest time between two cycle starts)."""
        lat = np.array(self.lateness_ns, dtype=float) / 1e6 if self.lateness_ns else np.zeros(0)
        return {
            "late_cycles": self.late,
            "overruns": self.overruns,
            "within_1ms": float(np.mean(np.abs(lat) <= 1.0)) if lat.size else None,
            "lateness_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
            "worst_gap_ms": self.worst_gap_ns / 1e6 if lat.size > 1 else None,
        }
