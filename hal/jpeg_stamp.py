"""A camera frame's exposure time, carried in its JPEG: a comment (COM) segment ``softhand-exposure-ns=N``.

``N`` is the middle of the frame's exposure in ``time.monotonic_ns()`` of the machine that reads the stream
(Linux's ``CLOCK_MONOTONIC``, the same in every process of it): a camera server on the controller's
machine can write it (the simulated camera does: the plant time of the pose it drew), and the frame is
then timed by its exposure rather than by its arrival, which comes later by the rendering, encoding,
transport and decoding, and by a varying amount on a loaded machine. A JPEG without the segment (any other
camera) has no exposure time, and its frames are timed by arrival as before.

A camera on another machine (a camera server streaming over the network) cannot stamp on this machine's
clock: it writes ``softhand-camera-ns=N`` instead, ``N`` the middle of the exposure on its own clock (any
clock that counts nanoseconds steadily: its ``CLOCK_MONOTONIC``), and the reader maps it to this machine's
(:class:`hal.clock_map.ClockMap`).

The segment is a standard JPEG marker (0xFFFE, ITU T.81 B.2.4.5): decoders skip it, so the image and
its pixels are the same with or without it.
"""

from __future__ import annotations

_SOI = b"\xff\xd8"
_COM = 0xFE
_SOS = 0xDA
PREFIX = b"softhand-exposure-ns="
#: an exposure on the camera's own clock
CAMERA_PREFIX = b"softhand-camera-ns="
#: how far into a JPEG its header segments are looked through for the stamp (bytes)
_HEADER_BYTES = 4096


def stamp_jpeg(data: bytes, exposure_ns: int, prefix: bytes = PREFIX) -> bytes:
    """``data`` (a JPEG) with a COM segment holding ``exposure_ns`` right after its start marker (``prefix``:
    :data:`PREFIX` for this machine's clock, :data:`CAMERA_PREFIX` for the camera's own)."""
    if not data.startswith(_SOI):
        raise ValueError("not a JPEG (no start-of-image marker)")
    payload = prefix + str(int(exposure_ns)).encode("ascii")
    return _SOI + bytes((0xFF, _COM)) + (len(payload) + 2).to_bytes(2, "big") + payload + data[2:]


def jpeg_exposure_ns(data: bytes | None, prefix: bytes = PREFIX) -> int | None:
    """The exposure time (ns) a JPEG's COM segment of ``prefix`` carries (:data:`PREFIX`: on this machine's
    clock; :data:`CAMERA_PREFIX`: on the camera's), or None: no JPEG, no such segment before the image data,
    or a segment that does not hold a number."""
    if not data or not data.startswith(_SOI):
        return None
    k, end = 2, min(len(data), _HEADER_BYTES)
    while k + 4 <= end and data[k] == 0xFF:
        marker = data[k + 1]
        if marker == _SOS:
            return None
        size = int.from_bytes(data[k + 2 : k + 4], "big")
        if size < 2:
            return None
        if marker == _COM:
            body = data[k + 4 : k + 2 + size]
            if body.startswith(prefix):
                digits = body[len(prefix) :]
                return int(digits) if digits.isdigit() else None
        k += 2 + size
    return None


__all__ = ["CAMERA_PREFIX", "PREFIX", "jpeg_exposure_ns", "stamp_jpeg"]
