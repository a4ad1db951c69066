"""Hypothesis feeds malformed reply lines to a real :class:`hal.serial_board.BoardLink` over a real
pseudo-terminal.

A board of the test's own (a thread holding the pty's master end) answers each request line with what
Hypothesis draws: random bytes, a valid frame with random words, a READ reply with one field broken, a
reply with another sequence number, a reply in two pieces, silence. Whatever arrives, a READ either
returns nine finite pressures or raises a :class:`hal.LinkError`, a write either succeeds on ``OK`` or
raises one; never another exception, and every attempt is counted in the link's statistics.
"""

from __future__ import annotations

import contextlib
import os
import threading
import tty
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hal
from hal.board_protocol import frame, parse
from hal.errors import ERROR_KINDS, LinkError
from hal.serial_board import BoardBackend

BOARD = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "board.toml"
GOOD_READ = ["P", "1234", *["1.0"] * 9, "4"]


def valid(seq: int, words: list[str]) -> bytes:
    """What a well-behaved board answers."""
    if words[0] == "READ":
        return frame(seq, *GOOD_READ)
    if words[0] == "PING":
        return frame(seq, "PONG", "test-board", "1")
    return frame(seq, "OK")


class PtyBoard:
    """The master end of a pty, answering each request line with ``self.reply(seq, words)``."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.reply: Callable[[int, list[str]], bytes] = valid
        self._stop = False
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        buf = b""
        while not self._stop:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                try:
                    seq, words = parse(line)
                except hal.BadReply:
                    continue
                with contextlib.suppress(OSError):
                    os.write(self.master, self.reply(seq, words))

    def close(self) -> None:
        self._stop = True
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def broken_read(seq: int, field: int, text: str) -> bytes:
    words = list(GOOD_READ)
    words[field % len(words)] = text
    return frame(seq, *words)


WORD = st.text(
    st.characters(min_codepoint=0x21, max_codepoint=0x7E, exclude_characters="*"), min_size=1, max_size=8
)

REPLIES = st.one_of(
    st.binary(max_size=300).map(lambda b: lambda seq, words: b + b"\n"),
    st.lists(WORD, min_size=1, max_size=14).map(lambda ws: lambda seq, words: frame(seq, *ws)),
    st.tuples(st.integers(0, 12), WORD).map(lambda a: lambda seq, words: broken_read(seq, *a)),
    st.integers(0, 255).map(lambda other: lambda seq, words: valid(other, words)),
    st.integers(1, 40).map(lambda cut: lambda seq, words: valid(seq, words)[:cut]),
    st.just(lambda seq, words: b""),
    st.just(lambda seq, words: frame(0, "ERR", 1, "bad-line") + valid(seq, words)),
    st.just(lambda seq, words: valid(seq, words).lower()),
)


@pytest.fixture(scope="module")
def board():
    pty = PtyBoard()
    config = hal.with_transport(
        hal.load_rig(BOARD),
        device=pty.path,
        timeout_s=0.02,
        retries=1,
        backoff_initial_s=0.001,
        backoff_max_s=0.002,
    )
    backend = BoardBackend(config)
    backend.open()
    yield pty, backend
    backend.close()
    pty.close()


@pytest.mark.timeout(120)
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(reply=REPLIES, write=st.booleans())
def test_any_reply_line_decodes_or_is_a_counted_link_error(board, reply, write: bool) -> None:
    pty, backend = board
    pty.reply = reply
    before = backend.stats.snapshot()
    try:
        if write:
            backend.call(lambda: backend.write_setpoints(np.zeros(9)))
        else:
            kpa = backend.call(backend.read_pressures)
            assert kpa.shape == (9,) and np.isfinite(kpa).all()
    except LinkError as exc:
        assert exc.kind in ERROR_KINDS
        after = backend.stats.snapshot()
        counted = sum(after["errors"].values()) - sum(before["errors"].values())
        # a request refused at once because the link is still backing off makes no attempt
        assert counted >= 1 or "is down" in str(exc), (exc, after)
    pty.reply = valid
