"""The simulated valve board: the line protocol of ``docs/serial-protocol.md`` on a pseudo-terminal.

Clients open :attr:`BoardServer.path` with pyserial, as they would ``/dev/ttyUSB0``. It follows the
document's rules as a device maker would: a line longer than 256 bytes (its ``\\n`` included) is
discarded through its line end and answered ``0 ERR 1 line-too-long``; a request with sequence number 0
is ``0 ERR 1 seq-0-reserved``; READ's ``t_ms`` counts from power-up and wraps at 2**32; ``TRIG [<ms>]``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import tty
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from hal.board_protocol import MAX_LINE, T_MS_WRAP, TRIG_DEFAULT_MS, TRIG_MAX_MS, frame, parse
from hal.errors import BadReply
from kinematics.names import CHANNELS
from sim.device import SimRigDevice


class BoardServer:
    """Answers one line per request line; garbage gets ``ERR 1`` (bad checksum) and is counted."""

    def __init__(self, device: SimRigDevice) -> None:
        self.device = device
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self._buf = b""
        self._overlong = False  # discarding the rest of a line that passed MAX_LINE
        self.lines = 0
        self.rejected = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: set[asyncio.Task] = set()

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        loop.add_reader(self.master, self._readable)

    def close(self) -> None:
        if self._loop is not None:
            self._loop.remove_reader(self.master)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def _readable(self) -> None:
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return
        self._buf += data
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            self.lines += 1
            if self._overlong or len(line) + 1 > MAX_LINE:
                self._overlong = False
                self.rejected += 1
                self._reply(frame(0, "ERR", 1, "line-too-long"))
                continue
            self._reply(self.handle(line))
        if len(self._buf) >= MAX_LINE:  # no line end within the limit: the rest of it is dropped too
            self._buf = b""
            self._overlong = True

    def _reply(self, reply: bytes | None) -> None:
        if reply is not None and self._loop is not None:
            task = self._loop.create_task(self._send(reply))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _send(self, reply: bytes) -> None:
        faults = self.device.faults
        if faults.take("no_reply"):
            return
        if fault := faults.take("late_reply"):
            await asyncio.sleep(float(fault.params["delay_s"]))
        if faults.take("truncated_frame"):
            reply = reply[: len(reply) // 2]
        elif faults.take("corrupt_frame"):
            reply = reply[:-4] + b"ZZ" + reply[-2:] if len(reply) > 4 else b"garbage\n"
        with contextlib.suppress(OSError):
            os.write(self.master, reply)

    def handle(self, line: bytes) -> bytes | None:
        """The reply to one request line (without its line end)."""
        try:
            seq, words = parse(line)
        except BadReply:
            self.rejected += 1
            return frame(0, "ERR", 1, "bad-line")
        if seq == 0:  # the board's own number: a host must not use it
            self.rejected += 1
            return frame(0, "ERR", 1, "seq-0-reserved")
        dev = self.device
        dev.sync()
        if fault := dev.faults.take("exception_reply"):
            return frame(seq, "ERR", 4, f"device-failure-{fault.params['code']}")
        cmd, args = words[0], words[1:]
        command = _COMMANDS.get(cmd)
        if command is None:
            return frame(seq, "ERR", 2, "unknown-command")
        if not command.accepts(args):
            return frame(seq, "ERR", 3, "bad-arguments")
        try:
            reply = command.run(dev, args)
        except ValueError:
            return frame(seq, "ERR", 3, "bad-number")
        return frame(seq, *reply)


class _Command(NamedTuple):
    """One board command: ``accepts(args)`` checks the argument shape, ``run(device, args)`` does it and
    returns the reply's words (``ValueError`` for a bad number)."""

    accepts: Callable[[list[str]], bool]
    run: Callable[[SimRigDevice, list[str]], tuple[object, ...]]


def _none(args: list[str]) -> bool:
    return not args


def _flag(args: list[str]) -> bool:
    return args in (["0"], ["1"])


def _ok(action: Callable[[SimRigDevice, list[str]], object]) -> Callable[..., tuple[object, ...]]:
    def run(dev: SimRigDevice, args: list[str]) -> tuple[object, ...]:
        action(dev, args)
        return ("OK",)

    return run


def _read(dev: SimRigDevice, args: list[str]) -> tuple[object, ...]:
    values = [f"{v:.1f}" for v in dev.plant.measured]
    t_ms = (dev.plant.t_ns - dev.t0_ns) // 1_000_000 % T_MS_WRAP  # since power-up, wrapping
    return ("P", t_ms, *values, dev.status_word())


def _trig_width(args: list[str]) -> bool:
    return not args or (len(args) == 1 and args[0].isdigit() and 1 <= int(args[0]) <= TRIG_MAX_MS)


_COMMANDS: dict[str, _Command] = {
    "PING": _Command(_none, lambda dev, args: ("PONG", "softhand-sim-board", 1)),
    "READ": _Command(_none, _read),
    "SET": _Command(
        lambda args: len(args) == len(CHANNELS),
        _ok(lambda dev, args: dev.set_setpoints(np.array([_num(a) for a in args]))),
    ),
    "SET1": _Command(
        lambda args: len(args) == 2 and args[0] in CHANNELS,
        _ok(lambda dev, args: dev.set_setpoint(CHANNELS.index(args[0]), _num(args[1]))),
    ),
    "VENT": _Command(_flag, _ok(lambda dev, args: dev.set_vent(args == ["1"]))),
    "PUMP": _Command(_flag, _ok(lambda dev, args: dev.set_pump(args == ["1"]))),
    "WDOG": _Command(
        lambda args: len(args) == 1 and args[0].isdigit() and int(args[0]) <= 65535,
        _ok(lambda dev, args: dev.set_watchdog(int(args[0]))),
    ),
    "CLEAR": _Command(_none, _ok(lambda dev, args: dev.clear_trip())),
    "TRIG": _Command(
        _trig_width,
        _ok(lambda dev, args: dev.pulse_trigger(float(args[0]) if args else float(TRIG_DEFAULT_MS))),
    ),
}


def _num(text: str) -> float:
    value = float(text)
    if not np.isfinite(value):
        raise ValueError(text)
    return value
