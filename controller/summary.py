"""``summary.json``: everything it holds is assembled here, and only here is it written and read.

The recorder writes it when the run folder opens (``"complete": false``) and again when it closes, with
the figures of the run (:func:`run_figures`: final state, loop timing, link, camera, ground truth) the
runner hands it. Keys (docs/run-folder.md): ``complete`` (the file is final), ``outcome`` (what became of
the trial: running, done, aborted, fault, not started), ``application_id, recording_id, started, trial,
rig, versions, counts, reconstruction_rate, faults``, then the run's figures.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from controller.events import RunnerState
from controller.trial import Trial
from hal.config import RigConfig

FILENAME = "summary.json"
#: The rows of a run folder: ``frames`` = ``reconstructed`` + ``dropped`` + ``failed``.
COUNT_KEYS = ("samples", "frames", "reconstructed", "dropped", "failed", "events")
#: The runner's stats that go into the summary's ``loop``.
LOOP_KEYS = (
    "cycles",
    "late_cycles",
    "overruns",
    "within_1ms",
    "lateness_p99_ms",
    "worst_gap_ms",
    "own_process",
    "scheduling",
)


def build_summary(
    *,
    complete: bool,
    application_id: str,
    recording_id: str,
    started_wall: float,
    trial: Trial | None,
    rig: RigConfig | None,
    counts: Mapping[str, int],
    faults: list[dict[str, Any]],
    extra: Mapping[str, Any],
) -> dict[str, Any]:
    """The summary of one run folder. ``started_wall``: ``time.time()`` at opening; ``trial`` a
    :class:`controller.trial.Trial` (or None), ``rig`` a :class:`hal.RigConfig` (or None); ``counts`` the
    rows written (samples, frames, and of the frames: reconstructed, dropped because the reconstruction was
    busy, failed with no pose; events); ``extra`` the run's figures, merged last."""
    return {
        # the file is final (the folder was closed), whatever became of the trial: that is `outcome`
        "complete": complete,
        "outcome": extra.get("final_state") or ("unknown" if complete else "running"),
        "application_id": application_id,
        "recording_id": recording_id,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started_wall)),
        "trial": trial.metadata() if trial is not None else None,
        "rig": rig_snapshot(rig),
        "versions": versions(),
        "counts": {k: counts.get(k, 0) for k in COUNT_KEYS},
        "reconstruction_rate": (counts["reconstructed"] / counts["frames"] if counts["frames"] else None),
        "faults": list(faults),
        **extra,
    }


def write_summary(run_dir: Path, summary: Mapping[str, Any]) -> None:
    """Write ``run_dir/summary.json`` atomically (a reader never sees half a file)."""
    tmp = run_dir / (FILENAME + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2, default=json_default) + "\n", encoding="utf-8")
    tmp.replace(run_dir / FILENAME)


def read_summary(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / FILENAME).read_text(encoding="utf-8"))


def run_figures(
    *,
    state: RunnerState,
    fault_reason: str | None,
    duration_s: float,
    rate_hz: float,
    stats: Mapping[str, Any],
    camera: Any = None,
    ground_truth: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The figures of a finished trial: ``stats`` from :meth:`controller.runner.TrialRunner.stats`,
    ``camera`` a :class:`controller.online.OnlineStats` (None: no camera), ``ground_truth`` from the
    simulator (None: none)."""
    extra: dict[str, Any] = {
        "final_state": state.value,
        "fault_reason": fault_reason,
        "duration_s": duration_s,
        "rate_hz": rate_hz,
        "loop": {k: stats.get(k) for k in LOOP_KEYS},
        "link": stats["link"],
        "camera": camera_figures(camera, duration_s) if camera is not None else None,
    }
    if ground_truth is not None:
        extra["ground_truth"] = ground_truth
    return extra


def camera_figures(s: Any, duration_s: float) -> dict[str, Any]:
    """Frames, drops (the reconstruction was busy), failures (no pose), success rate (of the frames
    attempted), stalls, fps and frame-to-pose latency (ms) of an
    :class:`controller.online.OnlineStats`."""
    lat = np.array(s.latencies_ms) if s.latencies_ms else np.zeros(0)
    attempted = s.frames - s.dropped
    return {
        "frames": s.frames,
        "reconstructed": s.reconstructed,
        "dropped_frames": s.dropped,
        "attempted": attempted,
        "failed_frames": attempted - s.reconstructed,
        "success_rate": s.reconstructed / attempted if attempted > 0 else None,
        "stalls": s.stalls,
        "errors": s.errors[:5],
        "fps": s.frames / duration_s if duration_s > 0 else None,
        "latency_ms": {
            "median": float(np.median(lat)) if lat.size else None,
            "p95": float(np.percentile(lat, 95)) if lat.size else None,
        },
    }


def ground_truth(truth: Callable[[list], dict[str, Any]], outcomes: list) -> dict[str, Any]:
    """``truth(outcomes)``, or the error it raised: ground truth is a bonus, never lose the run for it."""
    try:
        return truth(outcomes)
    except Exception as exc:
        return {"error": str(exc)}


def json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, RunnerState):
        return x.value
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def rig_snapshot(rig: RigConfig | None) -> dict[str, Any] | None:
    """The rig file as the run saw it: path, name, transport, sensor timeout and its raw table."""
    if rig is None:
        return None
    t = rig.transport
    return {
        "path": str(rig.path),
        "name": rig.name,
        "transport": t.describe(),
        "sensor_timeout_s": rig.sensor_timeout_s,
        "config": rig.raw,
    }


def versions() -> dict[str, str]:
    """Python's and the installed packages' versions that shape a run's results."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("softhand", "numpy", "rerun-sdk", "pymodbus", "opencv-python-headless", "scipy"):
        with contextlib.suppress(PackageNotFoundError):
            out[pkg] = version(pkg)
    return out
