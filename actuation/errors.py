"""The one exception base of :mod:`actuation`."""

from __future__ import annotations


class ActuationError(ValueError):
    """An actuators.toml, a sweep or a fit that cannot be used; the message names the file, key or
    channel and what to do. ``exit_code = 2``: bad input, printed by the CLI as one line."""

    exit_code = 2


class TooFewFrames(ActuationError):
    """A channel's part of the sweep had ``frames`` camera frames with an angle, fewer than ``needed``: a
    slower sweep gives the camera more frames per channel."""

    def __init__(self, message: str, frames: int, needed: int) -> None:
        super().__init__(message)
        self.frames = frames
        self.needed = needed
