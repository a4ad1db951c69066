"""Closing a finished trial's run folder: the camera's last frames, the run's figures, then summary.json.

Shared by the in-process runner (:class:`controller.machine.StateMachine`) and the front of the loop's
own process (:class:`controller.loop_runner.ProcessRunner`), which records while the loop runs elsewhere.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from controller.events import RunnerState
from controller.summary import ground_truth, read_summary, run_figures


def finish_run(
    recorder: Any,
    online: Any,
    truth: Callable[[list], dict[str, Any]] | None,
    *,
    state: RunnerState,
    fault_reason: str | None,
    t_end_s: float,
    rate_hz: float,
    stats: dict[str, Any],
) -> dict[str, Any]:
    """Close ``recorder`` (a :class:`controller.recorder.Recorder`) with the run's figures and return the
    written ``summary.json``. ``online``: the :class:`controller.online.OnlineReconstruction` (None: no
    camera), deactivated first so its last frames are recorded; ``truth``: the simulator's ground truth
    from the frames' outcomes (None: none); ``t_end_s``: the trial's duration; ``stats`` the runner's."""
    camera = gt = None
    if online is not None:
        online.deactivate()
        camera = online.stats
        if truth is not None:
            gt = ground_truth(truth, list(online.outcomes))
    figures = run_figures(
        state=state,
        fault_reason=fault_reason,
        duration_s=t_end_s,
        rate_hz=rate_hz,
        stats=stats,
        camera=camera,
        ground_truth=gt,
    )
    recorder.close(figures)
    return read_summary(recorder.run_dir)
