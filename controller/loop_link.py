"""The front's end of the pipes to the control loop's process (:mod:`controller.loop_proc`): start it, run
commands in it, receive what it sends, notice when it ends.

A plain subprocess (``python -m controller.loop_proc CMD_FD DATA_FD``), not multiprocessing: it needs no
resource tracker (which cannot start under Textual, whose captured stderr has no descriptor), it imports
only what the loop needs, and it runs in a session of its own, so a terminal's Ctrl-C reaches the front,
which pauses or aborts in order.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from multiprocessing.connection import Connection
from typing import Any

from controller.errors import ControllerError, LoopStartError


class LoopLink:
    """The loop's process and its two pipes.

    ``on_item(item)`` is called on the receiving thread for everything the loop sends (see
    :mod:`controller.loop_proc`), in order; for a command's reply it gets ``("snapshot", (state,
    fault_reason, t0_ns))`` just before the command's caller is woken. ``on_lost(reason)`` is called once
    if the process ends while not being stopped.
    """

    def __init__(
        self,
        config: Any,
        options: dict[str, Any],
        on_item: Callable[[tuple], None],
        on_lost: Callable[[str], None],
        start_timeout_s: float = 60.0,
    ) -> None:
        self.config = config
        self.options = options
        self.on_item = on_item
        self.on_lost = on_lost
        self.start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen | None = None
        self._commands: Connection | None = None
        self._data: Connection | None = None
        self._receiver: threading.Thread | None = None
        self._pending: dict[int, Future] = {}
        self._ids = itertools.count()
        self._send_lock = threading.Lock()
        self._stopping = False
        self._error: str | None = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> dict[str, Any]:
        """Start the process and wait until its loop cycles; returns its first stats. Raises
        :class:`ControllerError` when it cannot start (the rig did not open, it crashed)."""
        cmd_read, cmd_write = os.pipe()
        data_read, data_write = os.pipe()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "controller.loop_proc", str(cmd_read), str(data_write)],
                pass_fds=(cmd_read, data_write),
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        finally:
            os.close(cmd_read)
            os.close(data_write)
        self._commands = Connection(cmd_write, readable=False)
        self._data = Connection(data_read, writable=False)
        self._commands.send((self.config, self.options))
        first = self._first_message()
        if first[0] != "ready":
            self.stop()
            raise LoopStartError(f"the control loop's process could not start: {first[1]}")
        self._receiver = threading.Thread(target=self._receive, name="controller-loop-link", daemon=True)
        self._receiver.start()
        return first[1]

    def alive(self) -> bool:
        return (
            self.proc is not None
            and self.proc.poll() is None
            and self._commands is not None
            and not self._commands.closed
        )

    def on_receiver(self) -> bool:
        """Whether the caller is the receiving thread (which must not wait for a reply)."""
        return threading.current_thread() is self._receiver

    def call(self, name: str, *args: Any, timeout_s: float = 10.0) -> Any:
        """Run command ``name`` in the loop's process; return its result or raise its exception."""
        if not self.alive():
            raise ControllerError(
                "the control loop's process is not running; close this runner, make a new one"
            )
        future: Future = Future()
        ident = next(self._ids)
        self._pending[ident] = future
        self.send(("cmd", ident, name, args))
        try:
            return future.result(timeout_s)
        finally:
            self._pending.pop(ident, None)

    def send(self, message: tuple) -> None:
        """Send without waiting for an answer (a process gone is noticed by the receiver)."""
        with self._send_lock:
            if self._commands is None or self._commands.closed:
                return
            with contextlib.suppress(OSError):
                self._commands.send(message)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Close the command pipe (the loop vents, closes the rig, exits); wait for it, or kill it."""
        self._stopping = True
        with self._send_lock:
            if self._commands is not None:
                self._commands.close()
        if self.proc is not None:
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        if self._receiver is not None and not self.on_receiver():
            self._receiver.join(5.0)
        if self._data is not None and (self._receiver is None or not self._receiver.is_alive()):
            self._data.close()

    # -- receiving ------------------------------------------------------------------------------------
    def _first_message(self) -> tuple:
        """Wait for ``ready`` (or ``error``); what the loop said before it (its first log lines) and
        after it in the same batch is handled as usual."""
        assert self._data is not None and self.proc is not None
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self._data.poll(0.1):
                try:
                    batch = self._data.recv()
                except (EOFError, OSError):
                    break
                for k, item in enumerate(batch):
                    if item[0] in ("ready", "error"):
                        for rest in batch[k + 1 :]:
                            self._dispatch(rest)
                        return item
                    self._dispatch(item)
            if self.proc.poll() is not None:
                break
        code = self.proc.poll()
        if code is None:
            return ("error", f"no answer within {self.start_timeout_s:g} s")
        return ("error", f"it exited with code {code} before it was ready (see its message above)")

    def _receive(self) -> None:
        assert self._data is not None
        while True:
            try:
                batch = self._data.recv()
            except (EOFError, OSError):
                break
            for item in batch:
                self._dispatch(item)
        self._ended()

    def _dispatch(self, item: tuple) -> None:
        if item[0] == "reply":
            _, ident, ok, value, snapshot = item
            self.on_item(("snapshot", snapshot))
            future = self._pending.get(ident)
            if future is not None:
                future.set_result(value) if ok else future.set_exception(value)
        elif item[0] == "error":
            self._error = item[1]
        else:
            self.on_item(item)

    def _ended(self) -> None:
        for future in list(self._pending.values()):
            if not future.done():
                future.set_exception(ControllerError("the control loop's process ended"))
        if self._stopping:
            return
        code = self.proc.wait(5.0) if self.proc is not None else None
        with self._send_lock:
            if self._commands is not None:
                self._commands.close()
        self.on_lost(self._error or f"exit code {code}")
