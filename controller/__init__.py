"""softhand's controller: scripted grasp trials, safety interlocks, frame–pressure sync, online
reconstruction and recording. The API the TUI builds on is described in ``docs/controller.md``.

    trial = load_trial("examples/trials/bidirectional_grasp.toml", rig_config)
    runner = TrialRunner(rig, rig_config, trial, camera=camera, reconstructor=reconstructor)
    runner.start(); runner.wait(); runner.close()
"""

from __future__ import annotations

from controller import events
from controller.errors import ControllerError, TrialError
from controller.events import RunnerState
from controller.recorder import Recorder
from controller.runner import TrialRunner
from controller.timeline import Timeline, format_timeline, plan_timeline
from controller.trial import Trial
from controller.trial_file import load_trial, parse_trial

__all__ = [
    "ControllerError",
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
