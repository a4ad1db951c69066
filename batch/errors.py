"""The batch package's one exception base."""

from __future__ import annotations


class BatchError(Exception):
    """An input or output a batch cannot use; the message names it and says what to do (exit code 2)."""
