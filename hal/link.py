"""What every link shares: one owner thread, statistics, capped backoff, reconnection and the retry loop.

A link (:class:`hal.modbus.ModbusLink`, :class:`hal.serial_board.BoardLink`) is an :class:`OwnedLink`
that says how to open and close its transport and how one attempt of a request goes; this base decides
when to connect, when to give up, how a failure is counted and what the fault says. Like pymodbus'
split of transaction manager and framer: the retries and the classification live here once, the
framing in the subclass.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import TypeVar

from hal.config import Transport
from hal.errors import DeviceException, HalError, LinkLost
from hal.owner import OwnerThread
from hal.stats import Backoff, LinkStats

T = TypeVar("T")


class Retry(Exception):
    """One attempt failed in a way a new attempt may fix.

    ``kind`` is the statistics' error kind; ``note`` is recorded as ``"{what}: {note}"`` (``None``: the
    attempt recorded its errors itself); ``detail`` is named in the final fault for bad frames and stale
    replies.
    """

    def __init__(self, kind: str, note: str | None = None, detail: str = "") -> None:
        super().__init__(kind)
        self.kind = kind
        self.note = note
        self.detail = detail


class OwnedLink:
    """One connection to a device, every call on its own thread (:class:`hal.owner.OwnerThread`).

    ``on_connect`` callables run on the owner thread after every (re)connection, before any other
    request (the rig arms the device watchdog there). Subclasses implement :meth:`_open_transport`,
    :meth:`_close_transport`, :meth:`_is_open` and :meth:`_cannot_connect`, and name in the class
    attributes below what their faults say.
    """

    #: exceptions that mean the transport itself failed (the link drops the connection and goes down)
    connection_errors: tuple[type[BaseException], ...] = (OSError,)
    #: "{address}: {lost_phrase} during {what} ({error}); {reconnect_phrase}"
    lost_phrase = "connection lost"
    reconnect_phrase = "reconnecting with backoff"
    #: whose watchdog vents the rig when the link gives up
    watchdog_phrase = "the device watchdog"

    #: attempts of each request while the link warms up (its first connection: the warm-up request and
    #: the arming of the device watchdog): a slow first answer there is a slow start, not a dead device
    warm_up_attempts = 5

    def __init__(self, transport: Transport, thread_name: str) -> None:
        self.transport = transport
        self.stats = LinkStats(transport.describe())
        self.on_connect: list[Callable[[], None]] = []
        self._backoff = Backoff(transport.backoff_initial_s, transport.backoff_max_s)
        self._ever_connected = False
        self._warming = False
        self._urgent = False  # inside urgently(): a lost link is reopened at once (once per loss)
        self._reopen_now = False  # a loss happened and no urgent reopen has been tried since
        self._owner = OwnerThread(thread_name)

    # -- what a subclass provides (owner thread only) -------------------------------------------------
    def _open_transport(self) -> None:
        """Open the connection; raise one of :attr:`connection_errors` if it cannot be opened."""
        raise NotImplementedError

    def _close_transport(self) -> None:
        raise NotImplementedError

    def _is_open(self) -> bool:
        raise NotImplementedError

    def _cannot_connect(self, exc: BaseException) -> tuple[str, str]:
        """``(statistics message, fault message)`` for a failed connection attempt."""
        raise NotImplementedError

    def _warm_up(self) -> None:
        """A harmless request on the first connection, before ``on_connect`` arms the device watchdog:
        every module the request path needs is imported and every first-use cost paid by then."""

    # -- lifecycle ------------------------------------------------------------------------------------
    def open(self) -> None:
        """Connect now; :class:`LinkLost` if the device cannot be reached."""
        self._owner.call(self._connect_now)

    def close(self) -> None:
        def _close() -> None:
            if self._is_open():
                self._close_transport()
            self.stats.record_state("closed")

        with contextlib.suppress(HalError):
            self._owner.call(_close)
        self._owner.close()

    @property
    def up(self) -> bool:
        return self.stats.state == "up"

    def call(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on the owner thread (to group several requests without interleaving)."""
        return self._owner.call(fn)

    def submit(self, fn: Callable[[], T]) -> Future[T]:
        """Queue ``fn`` on the owner thread without waiting."""
        return self._owner.submit(fn)

    def urgently(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on the owner thread; if the link is down because of a loss, reopen it at once
        (the backoff waived, once per loss) so a vent can still get out while the port or the device
        can be reached. Afterwards the backoff applies again: no reconnect storm."""

        def run() -> T:
            self._urgent = True
            try:
                return fn()
            finally:
                self._urgent = False

        return self._owner.call(run)

    # -- the machinery (owner thread only) ------------------------------------------------------------
    def _connect_now(self) -> None:
        if self._is_open():
            return
        first = not self._ever_connected
        if not first:
            self.stats.record_reconnect_attempt()
        try:
            self._open_transport()
        except self.connection_errors as exc:
            recorded, message = self._cannot_connect(exc)
            self._backoff.failed()
            self.stats.record_error("connection", recorded)
            # a lost link is tried again after the backoff; the first connection is not (its opener fails)
            retry = "" if first else f"; retrying in {self._backoff.delay_s:.2f} s"
            raise LinkLost(f"{message}{retry}", "connection") from None
        self._ever_connected = True
        self._backoff.reset()
        self.stats.record_state("up")
        # the first connection is patient (warm_up_attempts per request) through the warm-up and the
        # hooks that arm the watchdog: a slow start is not a dead device
        self._warming = first
        try:
            if first:
                self._warm_up()
            for hook in self.on_connect:
                hook()
        except HalError:
            self._drop()
            raise
        finally:
            self._warming = False

    def _ensure_connected(self) -> None:
        if self._is_open():
            return
        if self._urgent and self._reopen_now:
            self._reopen_now = False  # one immediate try per loss; then the backoff again
            self._connect_now()
            return
        if not self._backoff.ready():
            raise LinkLost(
                f"{self.transport.describe()} is down ({self.stats.last_error}); "
                f"next reconnect attempt in {self._backoff.wait_s() * 1e3:.0f} ms",
                "connection",
            )
        self._connect_now()

    def _drop(self) -> None:
        """The connection is dead: close it and back off before the next attempt."""
        with contextlib.suppress(Exception):
            self._close_transport()
        self._backoff.failed()
        self._reopen_now = True
        self.stats.record_state("down")

    def transact(self, what: str, attempt: Callable[[], T]) -> T:
        """One request, retried ``transport.retries`` times; owner thread only.

        ``attempt()`` makes one attempt and returns the reply's value, or raises :class:`Retry`,
        :class:`hal.errors.DeviceException` (recorded by the attempt, not retried) or one of
        :attr:`connection_errors`. Every attempt lands in :attr:`stats`.
        """
        self._ensure_connected()
        t = self.transport
        start = time.perf_counter()
        attempts = 0
        kind, detail = "timeout", ""
        retries = max(t.retries, self.warm_up_attempts - 1) if self._warming else t.retries
        while attempts <= retries:
            attempts += 1
            try:
                value = attempt()
            except Retry as exc:
                kind, detail = exc.kind, exc.detail
                if exc.note is not None:
                    self.stats.record_error(kind, f"{what}: {exc.note}")
                continue
            except DeviceException:
                self.stats.record_failed(attempts)
                raise
            except self.connection_errors as exc:
                self.stats.record_error("connection", f"{what}: {exc}")
                self.stats.record_failed(attempts)
                self._drop()
                raise LinkLost(
                    f"{t.describe()}: {self.lost_phrase} during {what} ({exc}); {self.reconnect_phrase}",
                    "connection",
                ) from None
            self.stats.record_ok(time.perf_counter() - start, attempts)
            return value
        self.stats.record_failed(attempts)
        self._drop()
        tail = f"; {detail}" if detail and kind in ("bad_frame", "stale") else ""
        raise LinkLost(
            f"{t.describe()}: no valid reply to {what} in {attempts} attempt(s) "
            f"of {t.timeout_s * 1e3:.0f} ms (last: {kind}{tail}); "
            f"{self.watchdog_phrase} will vent the rig; {self.reconnect_phrase}",
            kind,
        )
