"""The line-based valve board (``transport.kind = "ascii-serial"``) on pyserial.

Protocol in ``docs/serial-protocol.md``; framing in :mod:`hal.board_protocol`. The port is owned by
one thread (:class:`hal.link.OwnedLink`). Each request waits ``timeout_s`` for its reply line; a
line that fails its checksum or makes no sense is counted as a bad frame and rejected, a reply with
another sequence number (a late answer to an earlier request) is dropped and counted as ``stale``.
"""

from __future__ import annotations

import contextlib
import os
import select
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import serial

from hal.board_protocol import MAX_LINE, TRIG_MAX_MS, frame, parse, parse_read
from hal.config import RigConfig, StatusBits
from hal.errors import BadReply, DeviceException, HalError
from hal.link import OwnedLink, Retry
from hal.rig import DeviceRig, PlainValues
from kinematics.names import CHANNELS

#: The board's status word (docs/serial-protocol.md): bit 0 watchdog tripped, 1 relief open, 2 pump on.
BOARD_STATUS_BITS = StatusBits(register=None, watchdog_tripped=0, relief_open=1, pump_on=2)


class BoardLink(OwnedLink):
    """One serial port speaking the board protocol; all calls on its owner thread.

    A slow host is not a dead board: a write the port took whole is done however late this thread got
    to look (pyserial 3.5 raises "Write timeout" for a completed write once its ``write_timeout`` has
    passed, which a main thread holding the interpreter lock turns into a lost port), and a timeout is
    declared only after a last look at what has already arrived. A line that has begun arriving is
    waited for whole (one more ``timeout_s``), so a stall cannot split one reply into two bad frames.
    """

    connection_errors = (serial.SerialException, OSError)
    lost_phrase = "port failed"
    reconnect_phrase = "reopening with backoff"
    watchdog_phrase = "the board's watchdog"

    def __init__(self, config: RigConfig) -> None:
        super().__init__(config.transport, f"hal-board {config.transport.describe()}")
        self.config = config
        self._port: serial.SerialBase | None = None
        self._fd: int | None = None  # the port's descriptor when it has one (a tty, a pty): our own I/O
        self._seq = 0
        self._buf = b""

    def request(self, *words: object, accept: Accept | None = None) -> Any:
        """Send one command and return its reply (``accept(words)``'s value, or the words after the
        sequence number)."""
        return self._owner.call(lambda: self.request_now(*words, accept=accept))

    # -- owner thread ---------------------------------------------------------------------------------
    def _open_transport(self) -> None:
        t = self.transport
        try:
            self._port = serial.serial_for_url(
                t.device,
                baudrate=t.baud,
                bytesize=t.bytesize,
                parity=t.parity,
                stopbits=t.stopbits,
                timeout=t.timeout_s,
                write_timeout=t.timeout_s,
            )
        except ValueError as exc:  # a malformed URL or setting: the device cannot be opened as given
            raise serial.SerialException(str(exc)) from None
        try:
            self._port.reset_input_buffer()
            self._fd = _fileno(self._port)
        except OSError:
            self._close_transport()
            raise
        self._buf = b""

    def _close_transport(self) -> None:
        self._fd = None
        if self._port is not None:
            port, self._port = self._port, None
            port.close()

    def _is_open(self) -> bool:
        return self._port is not None

    def _cannot_connect(self, exc: BaseException) -> tuple[str, str]:
        device = self.transport.device
        return (
            f"cannot open {device}: {exc}",
            f"cannot open the valve board on {device} ({exc}); check the cable and the device path "
            "in rig.toml",
        )

    def _warm_up(self) -> None:
        self.request_now("PING", accept=_expect("PONG"))

    def _write(self, data: bytes) -> None:
        """All of ``data`` onto the port within ``timeout_s``; a write whose bytes the port took is done."""
        assert self._port is not None
        if self._fd is None:  # a pyserial URL handler without a descriptor: its own write
            self._port.write(data)
            return
        view = memoryview(data)
        deadline = time.monotonic() + self.transport.timeout_s
        while True:
            with contextlib.suppress(BlockingIOError):  # the port's buffer is full: wait below
                view = view[os.write(self._fd, view) :]
            if not view:
                return
            _, ready, _ = select.select([], [self._fd], [], max(deadline - time.monotonic(), 0.0))
            if not ready and time.monotonic() >= deadline:
                raise serial.SerialTimeoutException(
                    f"the port took {len(data) - len(view)} of {len(data)} bytes in "
                    f"{self.transport.timeout_s * 1e3:.0f} ms"
                )

    def _read(self, timeout_s: float) -> bytes:
        """What arrives within ``timeout_s`` (0: only what is already there)."""
        assert self._port is not None
        if self._fd is None:
            self._port.timeout = timeout_s
            return self._port.read(max(1, self._port.in_waiting))
        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if not ready:
            return b""
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return b""
        if not data:  # readable and empty: the device is gone (a closed pty, an unplugged adapter)
            raise serial.SerialException("the port reported end of file (device disconnected?)")
        return data

    def _readline(self, deadline: float) -> bytes | None:
        """One line (without ``\\n``), or None when none came by ``deadline``; a line begun by then
        gets one more ``timeout_s`` to end."""
        extended = False
        while b"\n" not in self._buf:
            remaining = deadline - time.monotonic()
            chunk = self._read(max(remaining, 0.0))  # past the deadline: a last look, no wait
            if chunk:
                self._buf += chunk
                if len(self._buf) > MAX_LINE and b"\n" not in self._buf:
                    self._buf = b""
                    raise BadReply(f"more than {MAX_LINE} bytes without a line end")
                continue
            if remaining > 0:
                continue
            if self._buf and not extended:
                extended = True  # bytes of a line are here: the board is talking, let it finish
                deadline = time.monotonic() + self.transport.timeout_s
                continue
            return None
        line, self._buf = self._buf.split(b"\n", 1)
        return line

    def request_now(self, *words: object, accept: Accept | None = None) -> Any:
        """One command with retries (owner thread only). ``accept(words)`` checks the reply's words
        after the sequence number and returns the value (:class:`BadReply`: counted as a bad frame and
        asked again); without it, the words themselves."""
        return self.transact(str(words[0]), lambda: self._attempt(words, accept))

    def _next_seq(self) -> int:
        # 1..255 and wrapping to 1: 0 is the board's own, for a line it could not read
        self._seq = self._seq % 255 + 1
        return self._seq

    def _attempt(self, words: tuple[object, ...], accept: Accept | None) -> Any:
        what = words[0]
        seq = self._next_seq()  # a new number for every attempt: a late answer to the last is stale
        bad = False
        self._write(frame(seq, *words))
        deadline = time.monotonic() + self.transport.timeout_s
        while (line := self._readline_or_retry(deadline)) is not None:
            try:
                rseq, reply = parse(line)
            except BadReply as exc:
                bad = True
                self.stats.record_error("bad_frame", f"{what}: {exc}")
                continue  # a garbage line: keep listening until the deadline
            if rseq != seq:
                bad = bad or rseq == 0
                kind = "bad_frame" if rseq == 0 else "stale"
                note = "the board could not read a line" if rseq == 0 else f"dropped reply #{rseq}"
                self.stats.record_error(kind, f"{what}: {note}: {' '.join(reply)[:40]} (waiting for #{seq})")
                continue
            if reply[0] == "ERR":
                self._refused(words, reply)
            if accept is None:
                return reply
            try:
                return accept(reply)
            except BadReply as exc:  # a whole, valid line that does not answer this request
                raise Retry("bad_frame", str(exc), str(exc)) from None
        if self._buf:
            # part of a line and then silence for two timeouts: a truncated reply; dropped so it
            # cannot glue itself to the next one
            truncated, self._buf = self._buf[:40], b""
            raise Retry("bad_frame", f"truncated reply {truncated!r}")
        if bad:
            raise Retry("bad_frame")
        raise Retry("timeout", f"no reply in {self.transport.timeout_s * 1e3:.0f} ms")

    def _readline_or_retry(self, deadline: float) -> bytes | None:
        try:
            return self._readline(deadline)
        except BadReply as exc:
            raise Retry("bad_frame", str(exc)) from None

    def _refused(self, words: tuple[object, ...], reply: list[str]) -> None:
        code = int(reply[1]) if len(reply) > 1 and reply[1].isdigit() else 0
        self.stats.record_error("exception", f"{words[0]}: ERR {' '.join(reply[1:])}", code=code)
        raise DeviceException(
            f"{self.transport.describe()}: the valve board refused {' '.join(map(str, words))} "
            f"with {' '.join(reply)}; see docs/serial-protocol.md",
            code,
        )


Accept = Callable[[list[str]], Any]


def _expect(word: str) -> Accept:
    """An ``accept`` for replies that must be exactly ``word`` (OK) or start with it (PONG)."""

    def accept(reply: list[str]) -> list[str]:
        if reply[0] != word or (word == "OK" and len(reply) != 1):
            raise BadReply(f"answered {' '.join(reply)[:60]!r}, expected {word}")
        return reply

    return accept


_OK = _expect("OK")


def _fileno(port: serial.SerialBase) -> int | None:
    try:
        return int(port.fileno())
    except (AttributeError, NotImplementedError, OSError, ValueError, TypeError):
        return None


class BoardBackend:
    """Moves kPa as the board's text lines (``SET``, ``READ``, ``PUMP``, ``VENT``, ``WDOG``, ``CLEAR``,
    ``TRIG``). ``pressure_status`` is the status word that came with the last READ."""

    status_bits = BOARD_STATUS_BITS

    def __init__(self, config: RigConfig, link: BoardLink | None = None) -> None:
        self.config = config
        self.link = link or BoardLink(config)
        self.stats = self.link.stats
        self.on_connect = self.link.on_connect
        self.codec = PlainValues()
        self.clock: Callable[[], int] = time.monotonic_ns
        self.call = self.link.call
        self.urgently = self.link.urgently
        self.pressure_status: int | None = None

    def open(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()

    def _read(self) -> tuple[int, list[float], int]:
        # a reply that is not a valid READ (OK, PONG, a field that is no number) is asked again
        return self.link.request_now("READ", accept=_read_reply)

    def read_pressures(self) -> np.ndarray:
        _, kpa, status = self._read()
        self.pressure_status = status
        return np.array(kpa)

    def write_setpoints(self, raw: np.ndarray) -> None:
        self._ok("SET", *(f"{v:.1f}" for v in raw))

    def write_watchdog(self, timeout_ms: int) -> None:
        self._ok("WDOG", timeout_ms)

    def set_pump(self, on: bool) -> None:
        self._ok("PUMP", int(on))

    def set_vent(self, on: bool) -> None:
        self._ok("VENT", int(on))

    def clear_trip(self) -> None:
        self._ok("CLEAR")

    def read_status_word(self) -> int:
        return self._read()[2]

    def pulse(self, width_ms: float) -> None:
        """``TRIG <ms>``: the board makes a pulse of ``width_ms`` (rounded to whole ms, 1..1000)."""
        self._ok("TRIG", min(max(round(width_ms), 1), TRIG_MAX_MS))

    def _ok(self, *words: object) -> None:
        # anything but OK (a READ's P line, PONG) is counted as a bad frame and asked again
        self.link.request_now(*words, accept=_OK)


def _read_reply(words: list[str]) -> tuple[int, list[float], int]:
    return parse_read(words, len(CHANNELS))


class BoardRig(DeviceRig):
    """:class:`hal.rig.DeviceRig` on a :class:`BoardBackend` (the line-based valve board)."""

    def __init__(self, config: RigConfig, link: BoardLink | None = None) -> None:
        if config.transport.kind != "ascii-serial":
            raise HalError(f"{config.path}: BoardRig needs transport.kind = 'ascii-serial'")
        self._board = BoardBackend(config, link)
        super().__init__(config, self._board)

    @property
    def link(self) -> BoardLink:
        return self._board.link
