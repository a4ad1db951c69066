"""The one exception base of :mod:`analysis`."""

from __future__ import annotations


class AnalysisError(ValueError):
    """A run folder, human-hand file, analysis config or argument that the analysis cannot use.

    The message names the file, column, key or argument and what to change. ``exit_code`` lets the CLI
    report it as bad input (2) rather than as a crash.
    """

    exit_code = 2
