"""The line protocol of the simple valve board (``docs/serial-protocol.md``): framing and checksums.

A line is ``<seq> <WORD> [args...]*HH\\n``: ``seq`` 0..255 (the reply echoes it, so a late reply is never
taken for the answer to a later request), ASCII words separated by single spaces, ``HH`` the XOR of
every byte before the ``*`` as two upper-case hex digits.
"""

from __future__ import annotations

from hal.errors import BadReply

MAX_LINE = 256


def checksum(body: bytes) -> int:
    value = 0
    for b in body:
        value ^= b
    return value


def frame(seq: int, *words: object) -> bytes:
    """One line, ready to write."""
    body = " ".join([str(seq), *(str(w) for w in words)]).encode("ascii")
    return body + b"*%02X\n" % checksum(body)


def parse(line: bytes) -> tuple[int, list[str]]:
    """``(seq, words)`` of one received line (line end optional); :class:`BadReply` if malformed."""
    line = line.rstrip(b"\r\n")
    if len(line) > MAX_LINE:
        raise BadReply(f"line of {len(line)} bytes is longer than {MAX_LINE}")
    body, star, tail = line.rpartition(b"*")
    if not star:
        raise BadReply(f"line {line[:40]!r} has no '*HH' checksum")
    try:
        text = body.decode("ascii")
        want = int(tail.decode("ascii"), 16)
    except (UnicodeDecodeError, ValueError):
        raise BadReply(f"line {line[:40]!r} is not ASCII with a hex checksum") from None
    if len(tail) != 2 or checksum(body) != want:
        raise BadReply(f"line {line[:40]!r} fails its checksum")
    words = text.split(" ")
    if len(words) < 2 or not words[0].isdigit() or not 0 <= int(words[0]) <= 255:
        raise BadReply(f"line {text[:40]!r} does not start with a sequence number 0..255 and a word")
    return int(words[0]), words[1:]
