"""Waiting on a condition in a test: polled, with a deadline, never a fixed sleep."""

from __future__ import annotations

import time
from collections.abc import Callable


def poll(predicate: Callable[[], object], timeout_s: float = 5.0) -> bool:
    """Whether ``predicate()`` held within ``timeout_s`` seconds (checked every 10 ms, and once at the end)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())
