"""What the TUI needs from the controller: the runner's face (docs/controller.md) as a Protocol.

The app is written against :class:`RunnerLike` only, so unit tests can hand it a small fake and the
system tests the real :class:`controller.TrialRunner` on a rig in another process. The app never calls a
runner method on the UI thread: every call goes through :class:`tui.commands.CommandThread`.
"""

from __future__ import annotations

import queue
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

#: The runner's states by name (``controller.RunnerState`` members have these names).
IDLE, ARMED, RUNNING, PAUSED, DONE, ABORTED, FAULT = (
    "IDLE",
    "ARMED",
    "RUNNING",
    "PAUSED",
    "DONE",
    "ABORTED",
    "FAULT",
)
#: States in which a trial is under way: quitting asks first, starting another is refused.
ACTIVE_STATES = frozenset({RUNNING, PAUSED})
#: States in which a trial has ended and its run folder is complete.
ENDED_STATES = frozenset({DONE, ABORTED})


class RunnerLike(Protocol):
    """The part of ``controller.TrialRunner`` the TUI uses (names and meaning: docs/controller.md)."""

    @property
    def state(self) -> Any: ...  # a RunnerState; the TUI reads its ``.name``

    @property
    def fault_reason(self) -> str | None: ...

    @property
    def run_dir(self) -> Path | None: ...

    def start_loop(self) -> None: ...
    def load(self, trial: Any) -> None: ...
    def start(self) -> None: ...
    def pause(self) -> None: ...
    def resume(self) -> None: ...
    def abort(self) -> None: ...
    def estop(self, reason: str = "operator e-stop") -> None: ...
    def clear_fault(self) -> bool: ...
    def set_manual(self, channel: str, kpa: float) -> None: ...
    def set_manual_angle(self, finger: str, deg: float | None) -> None: ...
    def subscribe(self, maxsize: int = 1000) -> queue.Queue[Any]: ...
    def unsubscribe(self, q: queue.Queue[Any]) -> None: ...
    def stats(self) -> dict[str, Any]: ...
    def close(self) -> None: ...


class Connection(Protocol):
    """A connected rig with its runner: what a :data:`RunnerFactory` returns.

    ``close()`` stops the runner (which vents) and then closes the rig; it is called once, from a
    worker thread, when the app leaves.
    """

    runner: RunnerLike

    def close(self) -> None: ...


#: Opens the rig and builds the runner; called once, in a worker thread (it may block on I/O).
RunnerFactory = Callable[[], Connection]


def state_name(state: Any) -> str:
    """``RunnerState.RUNNING`` → ``"RUNNING"`` (plain strings pass through)."""
    return str(getattr(state, "name", state))
