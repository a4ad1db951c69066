"""hal.realtime: asking for SCHED_FIFO, in a thread of its own so the test's process keeps its policy."""

from __future__ import annotations

import os
import threading

import pytest

from hal.realtime import request_realtime

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no SCHED_FIFO here")


def _in_thread(priority: int) -> tuple[bool, str, int]:
    out: list = []

    def ask() -> None:
        granted, note = request_realtime(priority)
        out.append((granted, note, os.sched_getscheduler(0)))  # 0: this thread (Linux schedules threads)

    t = threading.Thread(target=ask)
    t.start()
    t.join(5)
    return out[0]


def _permitted(priority: int) -> bool:
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= priority


def test_priority_zero_asks_nothing():
    granted, note, policy = _in_thread(0)
    assert not granted and "loop_realtime_priority = 0" in note
    assert policy == os.SCHED_OTHER


def test_a_permitted_request_puts_the_thread_under_sched_fifo_and_a_refused_one_says_how_to_allow_it():
    granted, note, policy = _in_thread(7)
    if _permitted(7):
        assert granted and note == "SCHED_FIFO priority 7"
        assert policy == os.SCHED_FIFO
    else:
        assert not granted and "not permitted" in note and "ulimit -r" in note
        assert policy == os.SCHED_OTHER
