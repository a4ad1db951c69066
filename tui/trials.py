"""The trial picker's data: every trial file in a folder, loaded, planned and checked against the rig.

A trial that cannot be read, planned or that would leave a channel's limits is kept with its error, so
the picker shows the error where the trial is and the app refuses to start it. Loading and planning are
the controller's (``controller.load_trial``, ``controller.plan_timeline``); this module only gathers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinematics.names import CHANNELS

#: Trial files the picker lists.
PATTERN = "*.toml"
#: Samples of the planned profile the preview draws (the sparkline buckets them to its width).
PREVIEW_POINTS = 160


@dataclass(frozen=True)
class TrialEntry:
    """One trial file. ``trial`` and ``timeline`` are ``None`` when ``error`` says why it cannot run.

    ``timeline`` is a ``controller.Timeline``: ``times_s`` (T,) s, ``kpa`` (T, 9) kPa in CHANNELS order,
    ``total_s``.
    """

    path: Path
    name: str
    description: str
    trial: Any | None = None
    timeline: Any | None = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def duration_s(self) -> float | None:
        return None if self.timeline is None else float(self.timeline.total_s)

    def angle_plan(self) -> list[str]:
        """The angle steps of the planned timeline, one line each: ``angle 0.5 s: F2 → 40°, F3 → 30°``
        (the pressure profile below shows their feed-forward)."""
        if self.timeline is None:
            return []
        out = []
        for start, _end, label, text in getattr(self.timeline, "steps", ()):
            if text.startswith("angle "):
                out.append(f"{start:6.2f} s  step {label}: {text}")
        return out

    def profile(self, channel: str, points: int = PREVIEW_POINTS) -> list[float]:
        """The planned setpoint of one channel at ``points`` even times over the trial, kPa (empty when
        there is no plan). The timeline holds breakpoints, linear in between, so it is resampled."""
        if self.timeline is None:
            return []
        times = np.asarray(self.timeline.times_s, dtype=float)
        kpa = np.asarray(self.timeline.kpa, dtype=float)[:, CHANNELS.index(channel)]
        even = np.linspace(0.0, max(float(self.timeline.total_s), float(times[-1])), points)
        return np.interp(even, times, kpa).tolist()


def check_limits(timeline: Any, rig_config: Any) -> str | None:
    """Why the planned profile leaves a channel's limits, or ``None`` when it stays inside them."""
    kpa = np.asarray(timeline.kpa, dtype=float)
    times = np.asarray(timeline.times_s, dtype=float)
    for i, name in enumerate(CHANNELS):
        ch = rig_config.channel(name)
        for bound, bad in (
            (f"below p_min_kpa {ch.p_min_kpa:g}", kpa[:, i] < ch.p_min_kpa - 1e-9),
            (f"above p_max_kpa {ch.p_max_kpa:g}", kpa[:, i] > ch.p_max_kpa + 1e-9),
        ):
            if bad.any():
                k = int(np.argmax(bad))
                return f"{name} would be {kpa[k, i]:g} kPa at t = {times[k]:g} s, {bound} of the rig"
    return None


def describe(trial: Any) -> str:
    """A trial's description from its metadata (``description``, or object, operator and notes)."""
    text = getattr(trial, "description", None)
    if text:
        return str(text)
    parts = [
        f"{label}: {value}"
        for label, value in (
            ("object", getattr(trial, "object", "")),
            ("operator", getattr(trial, "operator", "")),
        )
        if value
    ]
    notes = getattr(trial, "notes", "")
    return "\n".join([*([" · ".join(parts)] if parts else []), *([str(notes)] if notes else [])])


def load_entry(
    path: Path,
    rig_config: Any,
    load: Callable[[Path], Any] | None = None,
    plan: Callable[[Any, Any], Any] | None = None,
) -> TrialEntry:
    """Load, plan and check one trial file; any error the controller raises is kept, not raised."""
    if load is None or plan is None:
        # lazy: the controller (numpy, scipy, the trial models) only when no loader is given, as in tests
        from controller import load_trial, plan_timeline

        load = load or (lambda p: load_trial(p, rig_config))
        plan = plan or plan_timeline
    try:
        trial = load(path)
    except Exception as exc:  # a broken file is shown in place, whatever the loader raised
        return TrialEntry(path, path.stem, "", error=str(exc) or type(exc).__name__)
    name = str(getattr(trial, "name", "") or path.stem)
    description = describe(trial)
    try:
        timeline = plan(trial, rig_config)
    except Exception as exc:
        return TrialEntry(path, name, description, trial, error=str(exc) or type(exc).__name__)
    error = check_limits(timeline, rig_config)
    return TrialEntry(path, name, description, trial, timeline, error)


def scan_trials(folder: Path, rig_config: Any, **kwargs: Any) -> list[TrialEntry]:
    """Every ``*.toml`` in ``folder`` (sorted by name) as a :class:`TrialEntry`."""
    return [load_entry(p, rig_config, **kwargs) for p in sorted(Path(folder).glob(PATTERN))]
