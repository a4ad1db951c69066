"""A camera's own clock mapped to this machine's: exposure stamps of a camera on another machine.

A camera server on another machine stamps each frame's exposure on its own clock (hal.jpeg_stamp's
``softhand-camera-ns``); the frame arrives here some delay later: the encoding, the network, the reading,
never less than the link's least delay and often more (a loaded host, a busy network). The offset between the
two clocks is taken from the frames that came quickest: ``arrival − stamp`` is the offset plus that frame's
delay, so its least over the recent frames is the offset plus the least delay (the minimum filter of
network clock synchronisation, as NTP's clock filter and TICSync take it). A stamp then maps to
``stamp + that least``: the exposure on this machine's clock, late by the link's least delay (a few ms
for a camera on the local network: a constant that the frames' own timing keeps; their jitter is gone).

Clocks drift apart (a camera's crystal by some tens of ppm: under a millisecond over the window of
:data:`WINDOW` frames, 10 s at 30 fps); the minimum over a sliding window follows it. A camera whose clock
jumps (restarted, set) gives delays far from the window's: the map starts again from that frame.
"""

from __future__ import annotations

import collections

#: frames whose delays the least is taken over
WINDOW = 300
#: a delay this much beyond the window's least (s): the camera's clock jumped back; starting again
JUMP_S = 2.0


class ClockMap:
    """Maps one camera's exposure stamps (ns, its clock) to this machine's ``time.monotonic_ns()``."""

    def __init__(self, window: int = WINDOW, jump_s: float = JUMP_S) -> None:
        self._delays: collections.deque[int] = collections.deque(maxlen=window)
        self._jump_ns = int(jump_s * 1e9)
        self.restarts = 0  # how often the camera's clock jumped and the map started again

    def map(self, stamp_ns: int, arrival_ns: int) -> int:
        """The exposure of a frame stamped ``stamp_ns`` on the camera's clock that arrived at ``arrival_ns``
        (this machine's clock), on this machine's clock: never after its arrival."""
        delay = arrival_ns - stamp_ns
        if self._delays and delay - min(self._delays) > self._jump_ns:
            self._delays.clear()  # its clock went back (or ours forward): the old offset is void
            self.restarts += 1
        self._delays.append(delay)
        return stamp_ns + min(self._delays)

    @property
    def offset_ns(self) -> int | None:
        """This machine's clock less the camera's, plus the link's least delay (ns); None before a frame."""
        return min(self._delays) if self._delays else None


__all__ = ["JUMP_S", "WINDOW", "ClockMap"]
