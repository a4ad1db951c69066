"""The one exception base of :mod:`hal`, and the kinds of failure a link reports.

Every message names the rig file, key, link or channel and says what to do. ``exit_code`` lets the
CLI print a :class:`HalError` as one line: 2 for bad input, 3 for a device or link that failed
(:class:`LinkError`), not a crash.
"""

from __future__ import annotations


class HalError(Exception):
    """Anything the hardware layer refuses or cannot do; the message says what to change or check."""

    exit_code = 2


class RigConfigError(HalError, ValueError):
    """A rig.toml that cannot be used: the message names the file, the key and the reason."""


class LinkError(HalError):
    """A transaction failed. ``kind`` is one of :data:`ERROR_KINDS`.

    Not bad input: the device or its link failed, so the CLI exits 3 (a fault), as for a FAULT in a trial.
    """

    exit_code = 3

    def __init__(self, message: str, kind: str) -> None:
        super().__init__(message)
        self.kind = kind


class LinkLost(LinkError):
    """The device stopped answering (or the connection dropped); the link reconnects with backoff.

    The rig's own watchdog vents the hand when no valid write reaches it, so a lost link leaves the
    hand safe; the caller should stop issuing setpoints and report the fault.
    """


class DeviceException(LinkError):
    """The device answered with a Modbus exception code (``code``); the link itself is fine."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message, "exception")
        self.code = code


class BadReply(LinkError):
    """A reply arrived but made no sense (wrong length, garbage line, bad checksum, value out of range)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, "bad_frame")


#: How link errors are classified in the statistics.
ERROR_KINDS: tuple[str, ...] = ("timeout", "bad_frame", "exception", "connection", "stale")
