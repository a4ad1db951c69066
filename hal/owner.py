"""One owner thread per link: pymodbus clients and serial ports are not thread-safe.

Every call on a link runs on that link's own thread, whichever thread asked for it, so a control loop,
a UI and a trigger timer can share one link without a lock of their own.
"""

from __future__ import annotations

import _thread
import threading
from collections.abc import Callable
from concurrent.futures import Future
from queue import SimpleQueue
from typing import Any, TypeVar

from hal.errors import HalError

T = TypeVar("T")


class _Call:
    """One queued call; ``done`` is a plain lock the caller blocks on (the cheapest wake-up there is:
    a Future's condition variable costs a control cycle about 15 % of its rate on a loaded machine)."""

    __slots__ = ("done", "error", "fn", "future", "result")

    def __init__(self, fn: Callable[[], Any], future: Future | None = None) -> None:
        self.fn = fn
        self.future = future
        self.result: Any = None
        self.error: BaseException | None = None
        self.done = _thread.allocate_lock()
        self.done.acquire()


class OwnerThread:
    """Runs submitted callables one at a time, in order, on one daemon thread."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._queue: SimpleQueue[_Call | None] = SimpleQueue()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._closed = False
        self._thread.start()

    def _loop(self) -> None:
        while (call := self._queue.get()) is not None:
            if call.future is not None and not call.future.set_running_or_notify_cancel():
                continue
            try:
                call.result = call.fn()
            except BaseException as exc:  # handed to the caller, who re-raises it
                call.error = exc
            if call.future is not None:
                if call.error is not None:
                    call.future.set_exception(call.error)
                else:
                    call.future.set_result(call.result)
            call.done.release()
        # closed: nobody will run what is still queued; fail it rather than leave callers blocked
        while not self._queue.empty():
            late = self._queue.get()
            if late is not None:
                late.error = HalError(f"{self.name}: the link closed before this request ran")
                if late.future is not None:
                    late.future.set_exception(late.error)
                late.done.release()

    def call(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on the owner thread and return its result (or raise its exception)."""
        if threading.current_thread() is self._thread:
            return fn()  # already on the owner thread (a hook calling back into the link)
        if self._closed:
            raise HalError(f"{self.name}: the link is closed; open the rig again")
        call = _Call(fn)
        self._queue.put(call)
        call.done.acquire()
        if call.error is not None:
            raise call.error
        return call.result

    def submit(self, fn: Callable[[], T]) -> Future[T]:
        """Queue ``fn`` without waiting; its outcome arrives in the returned Future."""
        if self._closed:
            raise HalError(f"{self.name}: the link is closed; open the rig again")
        future: Future[T] = Future()
        self._queue.put(_Call(fn, future))
        return future

    def close(self, timeout_s: float = 2.0) -> None:
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
