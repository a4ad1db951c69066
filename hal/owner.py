"""One owner thread per link: pymodbus clients and serial ports are not thread-safe.

Every call on a link runs on that link's own thread, whichever thread asked for it, so a control loop,
a UI and a trigger timer can share one link without a lock of their own.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future
from queue import SimpleQueue
from typing import Any, TypeVar

from hal.errors import HalError

T = TypeVar("T")


class OwnerThread:
    """Runs submitted callables one at a time, in order, on one daemon thread."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._queue: SimpleQueue[tuple[Callable[[], Any], Future] | None] = SimpleQueue()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._closed = False
        self._thread.start()

    def _loop(self) -> None:
        while (item := self._queue.get()) is not None:
            fn, future = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn())
            except BaseException as exc:  # handed to the caller, who re-raises it
                future.set_exception(exc)

    def call(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on the owner thread and return its result (or raise its exception)."""
        if threading.current_thread() is self._thread:
            return fn()  # already on the owner thread (a hook calling back into the link)
        return self.submit(fn).result()

    def submit(self, fn: Callable[[], T]) -> Future[T]:
        if self._closed:
            raise HalError(f"{self.name}: the link is closed; open the rig again")
        future: Future[T] = Future()
        self._queue.put((fn, future))
        return future

    def close(self, timeout_s: float = 2.0) -> None:
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
