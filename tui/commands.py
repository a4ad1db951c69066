"""Runner calls off the UI thread: one worker thread, in order, and e-stop past the queue.

A runner call may touch the device (e-stop vents, load checks the rig) and must never stall a redraw.
:class:`CommandThread` runs calls one after another on its own thread and reports each outcome through
``on_done(name, error)``, which the app turns into a thread-safe ``post_message``. :meth:`estop` does not
wait behind queued calls: it runs on a fresh thread at once, because venting cannot wait for a slow load.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

Done = Callable[[str, BaseException | None], None]


class CommandThread:
    """Calls ``fn()`` for each :meth:`submit` in order on one daemon thread."""

    def __init__(self, on_done: Done, name: str = "tui-commands") -> None:
        self._on_done = on_done
        self._queue: queue.Queue[tuple[str, Callable[[], Any]] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        self._closed = False

    def submit(self, name: str, fn: Callable[[], Any]) -> None:
        if not self._closed:
            self._queue.put((name, fn))

    def estop(self, fn: Callable[[], Any]) -> threading.Thread:
        """Run ``fn`` now on its own thread (not behind the queue)."""
        thread = threading.Thread(target=self._call, args=("estop", fn), name="tui-estop", daemon=True)
        thread.start()
        return thread

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            self._call(*item)

    def _call(self, name: str, fn: Callable[[], Any]) -> None:
        try:
            fn()
        except Exception as exc:  # reported to the operator, never swallowed
            self._on_done(name, exc)
        else:
            self._on_done(name, None)

    def close(self, timeout_s: float = 5.0) -> None:
        """Finish the queued calls, then stop the thread."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)
        self._thread.join(timeout_s)
