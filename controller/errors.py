"""The one exception base of :mod:`controller`; ``exit_code = 2`` makes the CLI print it as one line."""

from __future__ import annotations


class ControllerError(Exception):
    """Anything the controller refuses: the message names the file, line or step and what to change."""

    exit_code = 2


class TrialError(ControllerError, ValueError):
    """A trial.toml that cannot run: names the file, the line and the step (``path``, ``line``, ``step``)."""

    def __init__(self, message: str, path: str = "", line: int | None = None, step: str | None = None):
        where = path or "<trial>"
        if line is not None:
            where += f":{line}"
        if step is not None:
            where += f": step {step}"
        super().__init__(f"{where}: {message}")
        self.path = path
        self.line = line
        self.step = step
        self.reason = message


class LoopStartError(ControllerError):
    """The control loop's process could not start on the rig (its link or device failed as it opened):
    a fault of the rig, not bad input, so the CLI exits 3 as for a FAULT in a trial."""

    exit_code = 3
