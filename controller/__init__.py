"""softhand's controller: scripted grasp trials, safety interlocks, frame–pressure sync, online
reconstruction and recording. The API the TUI builds on is described in ``docs/controller.md``.

    trial = load_trial("examples/trials/bidirectional_grasp.toml", rig_config)
    runner = ProcessRunner(rig_config, trial, camera=camera, reconstructor=reconstructor)
    runner.start(); runner.wait(); runner.close()

:class:`ProcessRunner` runs the control loop in a process of its own (it opens the rig there);
:class:`TrialRunner` runs it in a thread of this one, on a rig you opened (tests, the simulator's twin).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from controller import events
    from controller.errors import ControllerError, TrialError
    from controller.events import RunnerState
    from controller.loop_runner import ProcessRunner
    from controller.recorder import Recorder
    from controller.runner import TrialRunner
    from controller.timeline import Timeline, format_timeline, plan_timeline
    from controller.trial import Trial
    from controller.trial_file import load_trial, parse_trial

# Each name is imported on first use (PEP 562): the control loop's own process imports
# controller.loop_proc, and must not pay for rerun (the recorder) or OpenCV it never uses.
_WHERE = {
    "events": "controller.events",
    "ControllerError": "controller.errors",
    "TrialError": "controller.errors",
    "RunnerState": "controller.events",
    "ProcessRunner": "controller.loop_runner",
    "Recorder": "controller.recorder",
    "TrialRunner": "controller.runner",
    "Timeline": "controller.timeline",
    "format_timeline": "controller.timeline",
    "plan_timeline": "controller.timeline",
    "Trial": "controller.trial",
    "load_trial": "controller.trial_file",
    "parse_trial": "controller.trial_file",
}


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'controller' has no attribute {name!r}")
    module = importlib.import_module(where)
    value = module if name == "events" else getattr(module, name)
    globals()[name] = value
    return value


__all__ = [
    "ControllerError",
    "ProcessRunner",
    "Recorder",
    "RunnerState",
    "Timeline",
    "Trial",
    "TrialError",
    "TrialRunner",
    "events",
    "format_timeline",
    "load_trial",
    "parse_trial",
    "plan_timeline",
]
