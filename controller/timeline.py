"""The planned setpoint profile of a trial on a rig (``--dry-run``): per channel, kPa over time.

Instant sets are drawn as the runner will execute them: at the channel's slew limit. A wait is planned at
its timeout (the longest it can take) and flagged, so the total is an upper bound when the trial waits.
An angle step is planned as its angle targets (degrees, per finger) and, for its channel, the pressure the
feed-forward asks for (the inverse of the finger's law on the branch of the motion); the outer loop's
corrections on the reconstructed θ come on top when it runs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from actuation import Branch, nominal_laws
from controller.program import Action, compile_program
from controller.trial import Trial
from hal.config import RigConfig
from kinematics.names import CHANNELS, FINGERS


@dataclass
class Timeline:
    """``times_s`` (T,) breakpoints, ``kpa`` (T, 9) setpoints in CHANNELS order (linear in between),
    ``total_s``; ``marks`` (t_s, name); ``steps`` (start_s, end_s, label, description); ``waits`` counts
    wait steps (each planned at its timeout)."""

    times_s: np.ndarray
    kpa: np.ndarray
    total_s: float
    marks: list[tuple[float, str]] = field(default_factory=list)
    steps: list[tuple[float, float, str, str]] = field(default_factory=list)
    waits: int = 0
    angles_deg: np.ndarray | None = None

    def at(self, t_s: float) -> np.ndarray:
        """Setpoints (9,) kPa at ``t_s``."""
        return np.array([np.interp(t_s, self.times_s, self.kpa[:, i]) for i in range(len(CHANNELS))])


def plan_timeline(
    trial: Trial, rig: RigConfig, program: list[Action] | None = None, laws: Mapping[str, Any] | None = None
) -> Timeline:
    """The profile ``trial`` commands on ``rig`` (a :class:`hal.RigConfig`). Without ``program`` the trial
    is validated against the rig and compiled here; with it, the caller has done both. ``laws``: the
    pressure → angle laws by channel for angle steps' feed-forward (None: the nominal laws)."""
    if program is None:
        trial.validate(rig, laws)
        program = compile_program(trial)
    laws = laws or nominal_laws()
    slew = np.array(rig.max_slew_kpa_s, dtype=float)
    t = 0.0
    current = np.zeros(len(CHANNELS))
    angle = np.full(len(FINGERS), np.nan)
    times = [0.0]
    rows = [current.copy()]
    angle_rows = [angle.copy()]
    marks: list[tuple[float, str]] = []
    steps: list[tuple[float, float, str, str]] = []
    waits = 0
    for action in program:
        start = t
        step = action.step
        if action.kind in ("set", "ramp"):
            target = current.copy()
            for name, kpa in step.pressures_kpa.items():
                target[CHANNELS.index(name)] = kpa
            need = float(np.max(np.abs(target - current) / slew))
            t += max(action.duration_s, need)
            current = target
            for name in step.pressures_kpa:
                if name in FINGERS:
                    angle[FINGERS.index(name)] = np.nan
            times.append(t)
            rows.append(current.copy())
        elif action.kind == "angle":
            target = current.copy()
            for name, deg in step.angles_deg.items():
                k = FINGERS.index(name)
                rising = not np.isfinite(angle[k]) or deg >= angle[k]
                branch = Branch.LOADING if rising else Branch.UNLOADING
                target[CHANNELS.index(name)] = laws[name].pressure_kpa(deg, branch)
                angle[k] = deg
            need = float(np.max(np.abs(target - current) / slew))
            t += max(action.duration_s, need)
            current = target
            times.append(t)
            rows.append(current.copy())
        elif action.kind == "hold":
            t += action.duration_s
            times.append(t)
            rows.append(current.copy())
        elif action.kind == "wait":
            waits += 1
            t += step.timeout_s
            times.append(t)
            rows.append(current.copy())
        elif action.kind == "mark":
            marks.append((t, step.name))
        steps.append((start, t, step.label, action.describe()))
        while len(angle_rows) < len(rows):
            angle_rows.append(angle.copy())
    return Timeline(np.array(times), np.array(rows), t, marks, steps, waits, np.array(angle_rows))


def format_timeline(timeline: Timeline, trial: Trial) -> str:
    """A plain-text plan: the steps with their times, then each used channel's breakpoints."""
    lines = [f"trial: {trial.name} ({trial.path})"]
    total = f"{timeline.total_s:.2f} s"
    if timeline.waits:
        total += f" at most ({timeline.waits} wait step(s) planned at their timeout)"
    lines.append(f"total duration: {total}")
    lines.append("steps:")
    for start, end, label, text in timeline.steps:
        lines.append(f"  {start:7.2f} – {end:7.2f} s  step {label:<6} {text}")
    lines.append("setpoints per channel (time s → kPa):")
    for i, c in enumerate(CHANNELS):
        col = timeline.kpa[:, i]
        if not np.any(col):
            lines.append(f"  {c}: 0 throughout")
            continue
        keep = [0] + [
            k
            for k in range(1, len(col))
            if col[k] != col[k - 1] or (k + 1 < len(col) and col[k + 1] != col[k])
        ]
        pts = "  ".join(f"{timeline.times_s[k]:.2f}→{col[k]:.4g}" for k in keep)
        lines.append(f"  {c}: {pts}")
    lines += _angle_lines(timeline)
    return "\n".join(lines)


def _angle_lines(timeline: Timeline) -> list[str]:
    """The angle targets of the fingers under angle control (time s → degrees; "–" pressure control)."""
    a = timeline.angles_deg
    if a is None or not np.isfinite(a).any():
        return []
    lines = [
        "angle targets per finger (time s → θ degrees; – under pressure control; the pressures above "
        "are the feed-forward's):"
    ]
    for k, f in enumerate(FINGERS):
        col = a[:, k]
        if not np.isfinite(col).any():
            continue
        same = [
            k2 == 0 or not (col[k2] == col[k2 - 1] or (np.isnan(col[k2]) and np.isnan(col[k2 - 1])))
            for k2 in range(len(col))
        ]
        pts = "  ".join(
            f"{timeline.times_s[j]:.2f}→" + ("–" if np.isnan(col[j]) else f"{col[j]:g}")
            for j in range(len(col))
            if same[j]
        )
        lines.append(f"  {f}: {pts}")
    return lines
