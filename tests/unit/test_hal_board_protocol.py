"""The valve board's line framing: round trips, and garbage is always a BadReply."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hal.board_protocol import checksum, frame, parse
from hal.errors import BadReply


def test_frame_and_parse_round_trip() -> None:
    line = frame(7, "SET", "10.0", "-5.5")
    assert line.endswith(b"\n") and b"*" in line
    assert parse(line) == (7, ["SET", "10.0", "-5.5"])
    body = b"7 SET 10.0 -5.5"
    assert line == body + b"*%02X\n" % checksum(body)
    assert frame(7, "SET1", "F1", "50.0") == b"7 SET1 F1 50.0*08\n"  # the example in docs/serial-protocol.md


@pytest.mark.parametrize(
    "line",
    [
        b"",
        b"garbage",
        b"7 OK*00",
        b"7 OK*ZZ",
        b"x OK*" + b"%02X" % checksum(b"x OK"),
        b"999 OK*" + b"%02X" % checksum(b"999 OK"),
        b"\xff\xfe*00",
    ],
)
def test_malformed_lines_are_bad_replies(line: bytes) -> None:
    with pytest.raises(BadReply):
        parse(line)


@given(st.binary(max_size=300))
def test_any_bytes_parse_or_raise_bad_reply(data: bytes) -> None:
    try:
        seq, words = parse(data)
    except BadReply:
        return
    assert 0 <= seq <= 255 and words


@given(
    st.integers(0, 255),
    st.lists(
        st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789.-", min_size=1, max_size=8), min_size=1, max_size=10
    ),
    st.integers(0, 30),
)
def test_one_flipped_byte_is_caught(seq: int, words: list[str], where: int) -> None:
    line = bytearray(frame(seq, *words).rstrip(b"\n"))
    i = where % len(line)
    line[i] ^= 0x01
    try:
        got = parse(bytes(line))
    except BadReply:
        return
    # a flip that leaves the checksum valid is impossible for single-bit errors on the body
    pytest.fail(f"flipped byte {i} went unnoticed: {got}")
