"""The line protocol of the simple valve board (``docs/serial-protocol.md``): framing, checksums and the
rules both ends follow.

A line is ``<seq> <WORD> [args...]*HH\\n``: ``seq`` 1..255 from the host (the reply echoes it, so a late
reply is never taken for the answer to a later request; 0 is the board's own, for a line it could not
read), words of printable ASCII separated by single spaces, ``HH`` the XOR of every byte before the
``*`` as two hex digits (sent upper-case, read in either case). A line is at most :data:`MAX_LINE`
bytes, its ``\\n`` included.
"""

from __future__ import annotations

from hal.errors import BadReply

#: The longest line either end sends or accepts, in bytes, the ``\n`` (and a ``\r`` before it) included.
MAX_LINE = 256
#: Sequence numbers the host uses (it counts up and wraps from 255 to 1); 0 is the board's, for a line
#: it could not read.
HOST_SEQS = range(1, 256)
#: The board's clock in READ wraps to 0 after this many ms (2**32, about 49.7 days).
T_MS_WRAP = 1 << 32
#: The width of a TRIG pulse, ms, when the request gives none; a given width must lie in 1..1000.
TRIG_DEFAULT_MS = 5
TRIG_MAX_MS = 1000


def checksum(body: bytes) -> int:
    value = 0
    for b in body:
        value ^= b
    return value


def frame(seq: int, *words: object) -> bytes:
    """One line, ready to write; :class:`ValueError` for a word that breaks the rules (a programming
    error: the driver's words are its own)."""
    parts = [str(seq), *(str(w) for w in words)]
    for part in parts:
        if not part or not all(0x21 <= ord(c) <= 0x7E and c != "*" for c in part):
            raise ValueError(f"{part!r} is not a word of the board protocol (printable ASCII, no '*')")
    body = " ".join(parts).encode("ascii")
    line = body + b"*%02X\n" % checksum(body)
    if len(line) > MAX_LINE:
        raise ValueError(f"a line of {len(line)} bytes is longer than {MAX_LINE}")
    return line


def parse(line: bytes) -> tuple[int, list[str]]:
    """``(seq, words)`` of one received line (line end optional); :class:`BadReply` if malformed."""
    if len(line) > MAX_LINE:
        raise BadReply(f"line of {len(line)} bytes is longer than {MAX_LINE}")
    line = line.rstrip(b"\n")
    line = line[:-1] if line.endswith(b"\r") else line
    body, star, tail = line.rpartition(b"*")
    if not star:
        raise BadReply(f"line {line[:40]!r} has no '*HH' checksum")
    try:
        text = body.decode("ascii")
        want = int(tail.decode("ascii"), 16)
    except (UnicodeDecodeError, ValueError):
        raise BadReply(f"line {line[:40]!r} is not ASCII with a hex checksum") from None
    if len(tail) != 2 or not tail.isalnum() or checksum(body) != want:
        raise BadReply(f"line {line[:40]!r} fails its checksum")
    words = text.split(" ")
    if any(not w or not w.isprintable() or not w.isascii() for w in words):
        raise BadReply(f"line {text[:40]!r} has an empty word or a control character")
    if len(words) < 2 or not words[0].isdigit() or len(words[0]) > 3 or int(words[0]) > 255:
        raise BadReply(f"line {text[:40]!r} does not start with a sequence number 0..255 and a word")
    return int(words[0]), words[1:]


def parse_read(words: list[str], channels: int) -> tuple[int, list[float], int]:
    """``(t_ms, kpa, status)`` of a READ reply's words (``P <t_ms> <kPa> x channels <status>``);
    :class:`BadReply` naming the field that is wrong."""
    if not words or words[0] != "P" or len(words) != channels + 3:
        raise BadReply(f"READ answered {' '.join(words)[:60]!r}, expected P <t_ms> <{channels} kPa> <status>")
    t_ms, status = words[1], words[-1]
    if not t_ms.isdigit() or int(t_ms) >= T_MS_WRAP:
        raise BadReply(f"READ reply's t_ms {t_ms[:20]!r} is not an integer 0..{T_MS_WRAP - 1}")
    if not status.isdigit() or int(status) > 255:
        raise BadReply(f"READ reply's status {status[:20]!r} is not an integer 0..255")
    kpa = []
    for text in words[2:-1]:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if value != value or value in (float("inf"), float("-inf")) or not _is_decimal(text):
            raise BadReply(f"READ reply's pressure {text[:20]!r} is not a decimal number")
        kpa.append(value)
    return int(t_ms), kpa, int(status)


def _is_decimal(text: str) -> bool:
    """``-12.5``, ``3``, ``0.0``: an optional minus, digits, an optional fraction (no exponent, no nan)."""
    digits = text[1:] if text.startswith("-") else text
    whole, dot, frac = digits.partition(".")
    return whole.isdigit() and (not dot or frac.isdigit())
