"""A runner with the devices it drives, closed together: what the app's runner factory returns."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class RigConnection:
    """``runner`` and the things to close after it, in order (camera, rig, a simulator process ...).

    :meth:`close` closes the runner first (it stops the loop and vents through the rig), then the rest;
    it runs every closer even when one fails, and raises the first failure afterwards.
    """

    runner: Any
    closers: list[Callable[[], Any]] = field(default_factory=list)
    closed: bool = False

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        errors: list[BaseException] = []
        for fn in [self.runner.close, *self.closers]:
            try:
                fn()
            except Exception as exc:  # keep closing the rest; report the first
                errors.append(exc)
        if errors:
            raise errors[0]


@contextlib.contextmanager
def closing_on_error(closers: list[Callable[[], Any]]):
    """Run ``closers`` (last first) if the block raises: a half-built connection closes what it opened."""
    try:
        yield closers
    except BaseException:
        for fn in reversed(closers):
            with contextlib.suppress(Exception):
                fn()
        raise
