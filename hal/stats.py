"""Per-link statistics: transactions, a latency histogram, errors by kind, reconnections."""

from __future__ import annotations

import bisect
import threading
import time
from collections import Counter, deque
from typing import Any

import numpy as np

#: Upper edges of the latency histogram bins, ms (the last bin is open).
LATENCY_EDGES_MS: tuple[float, ...] = (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500)


class LinkStats:
    """Counters of one link, safe to read from any thread while the link's owner thread writes them.

    ``errors`` counts by kind (:data:`hal.errors.ERROR_KINDS`); ``exception_codes`` counts Modbus
    exception codes; ``latency`` keeps a histogram and the last ``window`` latencies for percentiles.
    """

    def __init__(self, name: str, window: int = 4096) -> None:
        self.name = name
        self._lock = threading.Lock()
        self.transactions = 0
        self.ok = 0
        self.attempts = 0
        self.retries = 0
        self.errors: Counter[str] = Counter()
        self.exception_codes: Counter[int] = Counter()
        self.histogram = [0] * (len(LATENCY_EDGES_MS) + 1)
        self._recent: deque[float] = deque(maxlen=window)
        self.connects = 0
        self.reconnect_attempts = 0
        self.losses = 0
        self.state = "closed"
        self.last_error = ""
        self.last_loss_ns: int | None = None
        self.last_connect_ns: int | None = None
        self.reconnect_times_ns: deque[int] = deque(maxlen=64)

    def record_ok(self, latency_s: float, attempts: int) -> None:
        ms = latency_s * 1e3
        with self._lock:
            self.transactions += 1
            self.ok += 1
            self.attempts += attempts
            self.retries += attempts - 1
            self.histogram[_bin(ms)] += 1
            self._recent.append(ms)

    def record_error(self, kind: str, message: str, code: int | None = None) -> None:
        """One failed attempt (a transaction may see several before it succeeds or gives up)."""
        with self._lock:
            self.errors[kind] += 1
            if code is not None:
                self.exception_codes[code] += 1
            self.last_error = message

    def record_failed(self, attempts: int) -> None:
        with self._lock:
            self.transactions += 1
            self.attempts += attempts
            self.retries += max(attempts - 1, 0)

    def record_state(self, state: str) -> None:
        with self._lock:
            now = time.monotonic_ns()
            if state == "up":
                self.connects += 1
                self.last_connect_ns = now
            elif state == "down" and self.state == "up":
                self.losses += 1
                self.last_loss_ns = now
            self.state = state

    def record_reconnect_attempt(self) -> None:
        with self._lock:
            self.reconnect_attempts += 1
            self.reconnect_times_ns.append(time.monotonic_ns())

    def snapshot(self) -> dict[str, Any]:
        """A plain dict (JSON-friendly) of everything, latencies in ms."""
        with self._lock:
            recent = np.fromiter(self._recent, dtype=float)
            p50, p99 = np.percentile(recent, [50, 99]) if recent.size else (float("nan"),) * 2
            return {
                "name": self.name,
                "state": self.state,
                "transactions": self.transactions,
                "ok": self.ok,
                "attempts": self.attempts,
                "retries": self.retries,
                "errors": {k: int(v) for k, v in self.errors.items()},
                "exception_codes": {str(k): int(v) for k, v in self.exception_codes.items()},
                "latency_ms": {
                    "p50": float(p50),
                    "p99": float(p99),
                    "edges": list(LATENCY_EDGES_MS),
                    "histogram": list(self.histogram),
                },
                "connects": self.connects,
                "reconnect_attempts": self.reconnect_attempts,
                "losses": self.losses,
                "last_error": self.last_error,
                "last_loss_ns": self.last_loss_ns,
                "last_connect_ns": self.last_connect_ns,
                "reconnect_times_ns": list(self.reconnect_times_ns),
            }


def _bin(ms: float) -> int:
    return bisect.bisect_left(LATENCY_EDGES_MS, ms)


class Backoff:
    """Capped exponential backoff: ``initial_s``, doubling, at most ``max_s``; :meth:`reset` on success.

    ``ready()`` says whether the next attempt may go now; callers that ask more often than that get
    ``False`` and no traffic, so a fast control loop cannot turn into a reconnect storm.
    """

    def __init__(self, initial_s: float, max_s: float, clock=time.monotonic) -> None:
        self.initial_s = initial_s
        self.max_s = max_s
        self.clock = clock
        self.delay_s = 0.0
        self._next = 0.0

    def ready(self) -> bool:
        return self.clock() >= self._next

    def failed(self) -> None:
        self.delay_s = self.initial_s if self.delay_s == 0 else min(self.delay_s * 2, self.max_s)
        self._next = self.clock() + self.delay_s

    def reset(self) -> None:
        self.delay_s = 0.0
        self._next = 0.0

    def wait_s(self) -> float:
        return max(self._next - self.clock(), 0.0)
