"""The one exception base of :mod:`vision`."""

from __future__ import annotations


class VisionError(ValueError):
    """A calibration, frame source or frame that the vision pipeline cannot use.

    The message names the file, key or frame and what to change. ``exit_code`` lets the CLI print it
    as one line (bad input, 2) rather than a traceback.
    """

    exit_code = 2
