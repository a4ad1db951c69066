"""The one exception base of :mod:`tui`."""

from __future__ import annotations


class TuiError(Exception):
    """Something the TUI cannot do; the message says what to check. The CLI prints it as one line."""

    exit_code = 2
