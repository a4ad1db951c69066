"""Link statistics and the reconnection backoff."""

from __future__ import annotations

from hal.stats import Backoff, LinkStats


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_backoff_doubles_to_its_cap_and_resets() -> None:
    clock = Clock()
    b = Backoff(0.05, 0.4, clock=clock)
    assert b.ready()
    delays = []
    for _ in range(6):
        b.failed()
        delays.append(b.delay_s)
        assert not b.ready()
        clock.t += b.delay_s
        assert b.ready()
    assert delays == [0.05, 0.1, 0.2, 0.4, 0.4, 0.4]
    b.reset()
    assert b.ready() and b.delay_s == 0.0


def test_stats_count_kinds_codes_and_latency() -> None:
    s = LinkStats("test")
    s.record_state("up")
    for ms in (0.3, 0.4, 0.5, 12.0):
        s.record_ok(ms / 1e3, 1)
    s.record_error("timeout", "x")
    s.record_ok(0.4e-3, 2)
    s.record_error("exception", "y", code=2)
    s.record_failed(1)
    s.record_state("down")
    snap = s.snapshot()
    assert snap["transactions"] == 6 and snap["ok"] == 5 and snap["retries"] == 1
    assert snap["errors"] == {"timeout": 1, "exception": 1}
    assert snap["exception_codes"] == {"2": 1}
    assert sum(snap["latency_ms"]["histogram"]) == 5
    assert 0.39 < snap["latency_ms"]["p50"] < 0.41
    assert snap["losses"] == 1 and snap["state"] == "down"
