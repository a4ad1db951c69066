"""The line-based valve board (``transport.kind = "ascii-serial"``) on pyserial.

Protocol in ``docs/serial-protocol.md``; framing in :mod:`hal.board_protocol`. The port is owned by
one thread (:class:`hal.link.OwnedLink`). Each request waits ``timeout_s`` for its reply line; a
line that fails its checksum or makes no sense is counted as a bad frame and rejected, a reply with
another sequence number (a late answer to an earlier request) is dropped and counted as ``stale``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import serial

from hal.board_protocol import MAX_LINE, frame, parse
from hal.config import RigConfig, StatusBits
from hal.errors import BadReply, DeviceException, HalError
from hal.link import OwnedLink, Retry
from hal.rig import DeviceRig, PlainValues
from kinematics.names import CHANNELS

#: The board's status word (docs/serial-protocol.md): bit 0 watchdog tripped, 1 relief open, 2 pump on.
BOARD_STATUS_BITS = StatusBits(register=None, watchdog_tripped=0, relief_open=1, pump_on=2)


class BoardLink(OwnedLink):
    """One serial port speaking the board protocol; all calls on its owner thread."""

    connection_errors = (serial.SerialException, OSError)
    lost_phrase = "port failed"
    reconnect_phrase = "reopening with backoff"
    watchdog_phrase = "the board's watchdog"

    def __init__(self, config: RigConfig) -> None:
        super().__init__(config.transport, f"hal-board {config.transport.describe()}")
        self.config = config
        self._port: serial.SerialBase | None = None
        self._seq = 0
        self._buf = b""

    def request(self, *words: object) -> list[str]:
        """Send one command and return the words of its reply after the sequence number."""
        return self._owner.call(lambda: self.request_now(*words))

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
        except OSError:
            self._close_transport()
            raise
        self._buf = b""

    def _close_transport(self) -> None:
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

    def _readline(self, deadline: float) -> bytes | None:
        assert self._port is not None
        while b"\n" not in self._buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._port.timeout = remaining
            chunk = self._port.read(max(1, self._port.in_waiting))
            if chunk:
                self._buf += chunk
            if len(self._buf) > MAX_LINE and b"\n" not in self._buf:
                self._buf = b""
                raise BadReply(f"more than {MAX_LINE} bytes without a line end")
        line, self._buf = self._buf.split(b"\n", 1)
        return line

    def request_now(self, *words: object) -> list[str]:
        """One command with retries (owner thread only); the reply's words after the sequence number."""
        return self.transact(str(words[0]), lambda: self._attempt(words))

    def _attempt(self, words: tuple[object, ...]) -> list[str]:
        assert self._port is not None
        what = words[0]
        self._seq = (self._seq + 1) % 256
        seq = self._seq
        bad = False
        self._port.write(frame(seq, *words))
        deadline = time.monotonic() + self.transport.timeout_s
        while True:
            try:
                line = self._readline(deadline)
            except BadReply as exc:
                raise Retry("bad_frame", str(exc)) from None
            if line is None:
                break
            try:
                rseq, reply = parse(line)
            except BadReply as exc:
                bad = True
                self.stats.record_error("bad_frame", f"{what}: {exc}")
                continue  # a garbage line: keep listening until the deadline
            if rseq != seq:
                self.stats.record_error("stale", f"{what}: dropped reply #{rseq} (waiting for #{seq})")
                continue
            if reply[0] == "ERR":
                code = int(reply[1]) if len(reply) > 1 and reply[1].isdigit() else 0
                self.stats.record_error("exception", f"{what}: ERR {' '.join(reply[1:])}", code=code)
                raise DeviceException(
                    f"{self.transport.describe()}: the valve board refused {' '.join(map(str, words))} "
                    f"with {' '.join(reply)}; see docs/serial-protocol.md",
                    code,
                )
            return reply
        if self._buf:
            # part of a line and then silence: a truncated reply; drop it so it cannot glue itself
            # to the next one
            truncated, self._buf = self._buf[:40], b""
            raise Retry("bad_frame", f"truncated reply {truncated!r}")
        if bad:
            raise Retry("bad_frame")
        raise Retry("timeout", f"no reply in {self.transport.timeout_s * 1e3:.0f} ms")


class BoardBackend:
    """Moves kPa as the board's text lines (``SET``, ``READ``, ``PUMP``, ``VENT``, ``WDOG``, ``CLEAR``,
    ``TRIG``)."""

    status_bits = BOARD_STATUS_BITS

    def __init__(self, config: RigConfig, link: BoardLink | None = None) -> None:
        self.config = config
        self.link = link or BoardLink(config)
        self.stats = self.link.stats
        self.on_connect = self.link.on_connect
        self.codec = PlainValues()
        self.clock: Callable[[], int] = time.monotonic_ns
        self.call = self.link.call
        self._where = config.transport.describe()

    def open(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()

    def read_pressures(self) -> np.ndarray:
        reply = self.link.request_now("READ")
        if reply[0] != "P" or len(reply) != len(CHANNELS) + 3:
            self.stats.record_error("bad_frame", f"READ: unexpected reply {' '.join(reply)[:60]}")
            raise BadReply(f"{self._where}: READ answered {' '.join(reply)[:60]!r}")
        try:
            kpa = np.array([float(v) for v in reply[2 : 2 + len(CHANNELS)]])
        except ValueError:
            self.stats.record_error("bad_frame", "READ: a pressure is not a number")
            raise BadReply(f"{self._where}: READ reply has a non-number pressure") from None
        if not np.isfinite(kpa).all():
            raise BadReply(f"{self._where}: READ reply has a non-finite pressure")
        return kpa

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
        reply = self.link.request_now("READ")
        try:
            return int(reply[-1])
        except (ValueError, IndexError):
            raise BadReply(f"{self._where}: READ reply has no status word") from None

    def pulse(self, width_ms: float) -> None:
        """The board makes the pulse itself (its width is the board's); ``width_ms`` is ignored."""
        self._ok("TRIG")

    def _ok(self, *words: object) -> None:
        reply = self.link.request_now(*words)
        if reply != ["OK"]:
            raise BadReply(f"{words[0]} answered {' '.join(reply)[:60]!r}, expected OK")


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
