"""The exception of the calibration: a subclass of the package's one base, :class:`vision.errors.VisionError`."""

from __future__ import annotations

from vision.errors import VisionError


class CalibrateError(VisionError):
    """Board frames or a hand-rest frame the calibration cannot use; the message says which and what to do."""


__all__ = ["CalibrateError"]
