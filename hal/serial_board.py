"""The line-based valve board (``transport.kind = "ascii-serial"``) on pyserial.

Protocol in ``docs/serial-protocol.md``; framing in :mod:`hal.board_protocol`. The port is owned by
one thread (:class:`hal.owner.OwnerThread`). Each request waits ``timeout_s`` for its reply line; a
line that fails its checksum or makes no sense is counted as a bad frame and rejected, a reply with
another sequence number (a late answer to an earlier request) is dropped and counted as ``stale``.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np
import serial

from hal.board_protocol import MAX_LINE, frame, parse
from hal.config import RigConfig
from hal.errors import BadReply, DeviceException, HalError, LinkLost
from hal.limits import check_setpoints
from hal.owner import OwnerThread
from hal.roles import PressureSample, RigStatus
from hal.stats import Backoff, LinkStats
from kinematics.names import CHANNELS


class BoardLink:
    """One serial port speaking the board protocol; all calls on its owner thread."""

    def __init__(self, config: RigConfig) -> None:
        self.config = config
        self.transport = config.transport
        self.stats = LinkStats(self.transport.describe())
        self._backoff = Backoff(self.transport.backoff_initial_s, self.transport.backoff_max_s)
        self._port: serial.SerialBase | None = None
        self._seq = 0
        self._buf = b""
        self._ever = False
        self.on_connect: list[Any] = []
        self._owner = OwnerThread(f"hal-board {self.transport.describe()}")

    def open(self) -> None:
        self._owner.call(self._connect_now)

    def close(self) -> None:
        def _close() -> None:
            if self._port is not None:
                self._port.close()
                self._port = None
            self.stats.record_state("closed")

        with contextlib.suppress(HalError):
            self._owner.call(_close)
        self._owner.close()

    def call(self, fn):
        return self._owner.call(fn)

    def request(self, *words: object) -> list[str]:
        """Send one command and return the words of its reply after the sequence number."""
        return self._owner.call(lambda: self.request_now(*words))

    # -- owner thread ---------------------------------------------------------------------------------
    def _connect_now(self) -> None:
        t = self.transport
        if self._ever:
            self.stats.record_reconnect_attempt()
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
        except (serial.SerialException, OSError, ValueError) as exc:
            self._backoff.failed()
            self.stats.record_error("connection", f"cannot open {t.device}: {exc}")
            raise LinkLost(
                f"cannot open the valve board on {t.device} ({exc}); check the cable and the device path "
                f"in rig.toml; retrying in {self._backoff.delay_s:.2f} s",
                "connection",
            ) from None
        self._port.reset_input_buffer()
        self._buf = b""
        self._ever = True
        self._backoff.reset()
        self.stats.record_state("up")
        try:
            for hook in self.on_connect:
                hook()
        except HalError:
            self._drop()
            raise

    def _drop(self) -> None:
        if self._port is not None:
            with contextlib.suppress(Exception):
                self._port.close()
            self._port = None
        self._backoff.failed()
        self.stats.record_state("down")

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
        t = self.transport
        if self._port is None:
            if not self._backoff.ready():
                raise LinkLost(
                    f"{t.describe()} is down ({self.stats.last_error}); next attempt in "
                    f"{self._backoff.wait_s() * 1e3:.0f} ms",
                    "connection",
                )
            self._connect_now()
        assert self._port is not None
        start = time.perf_counter()
        kind = "timeout"
        attempts = 0
        while attempts <= t.retries:
            attempts += 1
            self._seq = (self._seq + 1) % 256
            seq = self._seq
            kind = "timeout"
            try:
                self._port.write(frame(seq, *words))
                deadline = time.monotonic() + t.timeout_s
                while True:
                    line = self._readline(deadline)
                    if line is None:
                        raise TimeoutError
                    try:
                        rseq, reply = parse(line)
                    except BadReply as exc:
                        kind = "bad_frame"
                        self.stats.record_error(kind, f"{words[0]}: {exc}")
                        continue  # a garbage line: keep listening until the deadline
                    if rseq != seq:
                        self.stats.record_error(
                            "stale", f"{words[0]}: dropped reply #{rseq} (waiting for #{seq})"
                        )
                        continue
                    break
            except TimeoutError:
                if self._buf:
                    # part of a line and then silence: a truncated reply; drop it so it cannot glue
                    # itself to the next one
                    kind = "bad_frame"
                    self.stats.record_error(kind, f"{words[0]}: truncated reply {self._buf[:40]!r}")
                    self._buf = b""
                elif kind != "bad_frame":
                    self.stats.record_error("timeout", f"{words[0]}: no reply in {t.timeout_s * 1e3:.0f} ms")
                continue
            except BadReply as exc:
                kind = "bad_frame"
                self.stats.record_error(kind, f"{words[0]}: {exc}")
                continue
            except (serial.SerialException, OSError) as exc:
                self.stats.record_error("connection", f"{words[0]}: {exc}")
                self.stats.record_failed(attempts)
                self._drop()
                raise LinkLost(
                    f"{t.describe()}: port failed during {words[0]} ({exc}); reopening", "connection"
                ) from None
            if reply[0] == "ERR":
                code = int(reply[1]) if len(reply) > 1 and reply[1].isdigit() else 0
                self.stats.record_error("exception", f"{words[0]}: ERR {' '.join(reply[1:])}", code=code)
                self.stats.record_failed(attempts)
                raise DeviceException(
                    f"{t.describe()}: the valve board refused {' '.join(map(str, words))} "
                    f"with {' '.join(reply)}; see docs/serial-protocol.md",
                    code,
                )
            self.stats.record_ok(time.perf_counter() - start, attempts)
            return reply
        self.stats.record_failed(attempts)
        self._drop()
        raise LinkLost(
            f"{t.describe()}: no valid reply to {words[0]} in {attempts} attempt(s) "
            f"of {t.timeout_s * 1e3:.0f} ms "
            f"(last: {kind}); the board's watchdog will vent the rig; reopening with backoff",
            kind,
        )


class BoardTrigger:
    def __init__(self, link: BoardLink) -> None:
        self.link = link
        self.pulses = 0

    def pulse(self, duration_ms: float | None = None) -> None:
        """The board makes the pulse itself (its width is the board's); ``duration_ms`` is ignored."""
        _ok(self.link.request("TRIG"), "TRIG")
        self.pulses += 1


class BoardRig:
    """Satisfies :class:`hal.roles.Rig` over the line-based valve board."""

    def __init__(self, config: RigConfig, link: BoardLink | None = None) -> None:
        if config.transport.kind != "ascii-serial":
            raise HalError(f"{config.path}: BoardRig needs transport.kind = 'ascii-serial'")
        self.config = config
        self.link = link or BoardLink(config)
        self._watchdog_ms = config.watchdog.timeout_ms
        self.link.on_connect.append(self._arm_now)
        self.trigger = BoardTrigger(self.link) if config.trigger is not None else None

    def connect(self) -> BoardRig:
        self.link.open()
        return self

    def close(self) -> None:
        with contextlib.suppress(HalError):
            self.vent(True)
        self.link.close()

    def __enter__(self) -> BoardRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def read_pressures(self) -> PressureSample:
        t0 = time.monotonic_ns()
        reply = self.link.request("READ")
        t1 = time.monotonic_ns()
        if reply[0] != "P" or len(reply) != len(CHANNELS) + 3:
            self.link.stats.record_error("bad_frame", f"READ: unexpected reply {' '.join(reply)[:60]}")
            raise BadReply(f"{self.config.transport.describe()}: READ answered {' '.join(reply)[:60]!r}")
        try:
            kpa = np.array([float(v) for v in reply[2 : 2 + len(CHANNELS)]])
        except ValueError:
            self.link.stats.record_error("bad_frame", "READ: a pressure is not a number")
            raise BadReply(
                f"{self.config.transport.describe()}: READ reply has a non-number pressure"
            ) from None
        if not np.isfinite(kpa).all():
            raise BadReply(f"{self.config.transport.describe()}: READ reply has a non-finite pressure")
        return PressureSample((t0 + t1) // 2, kpa)

    def write_setpoints(self, kpa: np.ndarray) -> None:
        values = check_setpoints(self.config, kpa)
        _ok(self.link.request("SET", *(f"{v:.1f}" for v in values)), "SET")

    def exchange(self, kpa: np.ndarray) -> PressureSample:
        """SET, then READ, as one call on the port's thread."""
        values = check_setpoints(self.config, kpa)

        def cycle() -> PressureSample:
            _ok(self.link.request_now("SET", *(f"{v:.1f}" for v in values)), "SET")
            return self.read_pressures()

        return self.link.call(cycle)

    def set_pump(self, on: bool) -> None:
        _ok(self.link.request("PUMP", int(bool(on))), "PUMP")

    def vent(self, on: bool = True) -> None:
        _ok(self.link.request("VENT", int(bool(on))), "VENT")

    def arm_watchdog(self, timeout_ms: int | None = None) -> None:
        if timeout_ms is not None:
            self._watchdog_ms = int(timeout_ms)
        self.link.call(self._arm_now)

    def _arm_now(self) -> None:
        _ok(self.link.request_now("WDOG", self._watchdog_ms), "WDOG")

    def feed_watchdog(self) -> None:
        self.arm_watchdog()

    def read_status(self) -> RigStatus:
        reply = self.link.request("READ")
        try:
            raw = int(reply[-1])
        except (ValueError, IndexError):
            raise BadReply(f"{self.config.transport.describe()}: READ reply has no status word") from None
        return RigStatus(bool(raw & 1), bool(raw & 2), bool(raw & 4), raw)

    def clear_trip(self) -> None:
        _ok(self.link.request("CLEAR"), "CLEAR")

    def link_stats(self) -> dict[str, Any]:
        return self.link.stats.snapshot()


def _ok(reply: list[str], what: str) -> None:
    if reply != ["OK"]:
        raise BadReply(f"{what} answered {' '.join(reply)[:60]!r}, expected OK")
