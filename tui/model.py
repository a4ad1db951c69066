"""What the live view shows, folded from the runner's events: pure Python, no Textual, no I/O.

:class:`LiveModel` takes events (``controller.events``) one at a time and keeps the latest values, a short
history per channel, the figures of the link and the camera, and the log lines. The app drains the
runner's queue into it on a timer and then redraws from it, so a burst of events costs one redraw.
Events are told apart by their class name, so the model works with the controller's dataclasses and with
any object of the same shape.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinematics.names import CHANNELS, FINGERS
from tui.contract import IDLE, state_name

#: Samples of history per channel (the runner decimates to ~20 Hz: about 10 s).
HISTORY = 200

#: The event log's two clocks: seconds since the trial's start (the runner's ``t_s`` during a trial, the
#: ``time_s`` of the run folder's tables) and seconds since the TUI started (everything outside a trial).
TRIAL_CLOCK, SESSION_CLOCK = "trial", "session"


@dataclass(frozen=True)
class LogLine:
    """One line of the event log: ``t_s`` seconds on ``clock`` (:data:`TRIAL_CLOCK` or
    :data:`SESSION_CLOCK`), level and text."""

    t_s: float
    level: str  # "info" | "warning" | "error" | "step" | "mark" | "state"
    text: str
    clock: str = TRIAL_CLOCK


@dataclass
class LiveModel:
    """The state of the rig as last reported. Arrays are (9,) in CHANNELS order, kPa; θ (6,) degrees."""

    state: str = IDLE
    reason: str = ""
    fault_reason: str = ""
    step: str = ""
    t_s: float = 0.0
    cycle: int = 0
    setpoints_kpa: np.ndarray = field(default_factory=lambda: np.full(len(CHANNELS), np.nan))
    pressures_kpa: np.ndarray = field(default_factory=lambda: np.full(len(CHANNELS), np.nan))
    outputs: np.ndarray = field(default_factory=lambda: np.full(len(CHANNELS), np.nan))
    history: dict[str, deque[float]] = field(
        default_factory=lambda: {c: deque(maxlen=HISTORY) for c in CHANNELS}
    )
    theta_deg: np.ndarray = field(default_factory=lambda: np.full(len(FINGERS), np.nan))
    #: the angle targets (6,) deg of the fingers under angle control (NaN: pressure control)
    angle_targets_deg: np.ndarray = field(default_factory=lambda: np.full(len(FINGERS), np.nan))
    frames: int = 0
    frames_ok: int = 0
    #: frames the reconstruction took and found no pose for (the dropped ones, never taken, are the
    #: runner's ``dropped_frames``)
    frames_failed: int = 0
    last_failure: str = ""
    latency_ms: float = math.nan
    stats: dict[str, Any] = field(default_factory=dict)
    log: deque[LogLine] = field(default_factory=lambda: deque(maxlen=500))
    #: log lines not yet shown (the app moves them into its RichLog)
    pending_log: list[LogLine] = field(default_factory=list)
    events: int = 0
    #: the latched fault (if any) ended a trial, so that trial's run folder is the latest one
    fault_ended_trial: bool = False
    #: bumps whenever anything visible changed, so the app redraws only then
    version: int = 0
    #: a trial's clock is running: its events carry trial time (from the start until the state change that
    #: ends it, that one included)
    in_trial: bool = False
    #: the session clock, s (monotonic); its zero is when the model was made, i.e. when the TUI started
    session_clock: Callable[[], float] = field(default=time.monotonic, repr=False)
    session_t0: float = field(default=math.nan, repr=False)

    def __post_init__(self) -> None:
        if math.isnan(self.session_t0):
            self.session_t0 = self.session_clock()

    # -- folding events ---------------------------------------------------------------------------------
    def apply(self, event: Any) -> None:
        """Fold one event into the model (unknown kinds go to the log as they are)."""
        handler = getattr(self, f"_on_{type(event).__name__}", None)
        self.events += 1
        self.version += 1
        if handler is None:
            self._log(getattr(event, "t_s", self.t_s), "info", repr(event))
            return
        handler(event)

    def _on_StateChanged(self, ev: Any) -> None:
        previous = state_name(ev.previous)
        self.state = state_name(ev.state)
        if self.state == "FAULT":
            self.fault_ended_trial = previous in ("RUNNING", "PAUSED")
        self.reason = ev.reason or ""
        if self.state == "FAULT":
            self.fault_reason = ev.reason or self.fault_reason
        else:
            self.fault_reason = ""
        if self.state not in ("RUNNING", "PAUSED"):
            self.step = ""
        text = f"{previous} → {self.state}" + (f": {ev.reason}" if ev.reason else "")
        # the runner stamps a trial's events, its start and its end included, with trial time; outside a
        # trial its times count from its loop's start, which the TUI does not know: those lines get the
        # session clock, read when the event arrives (within one redraw tick, 1/DRAIN_HZ)
        if self.state in ("RUNNING", "PAUSED"):
            self.in_trial = True
        self._log(ev.t_s, "error" if self.state == "FAULT" else "state", text)
        if self.state not in ("RUNNING", "PAUSED"):
            self.in_trial = False

    def _on_StepStarted(self, ev: Any) -> None:
        self.step = f"step {ev.index + 1} {ev.kind}" + (f": {ev.description}" if ev.description else "")
        if ev.kind != "mark":  # a mark step is logged by its Mark event, once
            self._log(ev.t_s, "step", self.step)

    def _on_Mark(self, ev: Any) -> None:
        self._log(ev.t_s, "mark", f"mark {ev.name}")

    def _on_Sample(self, ev: Any) -> None:
        self.t_s = float(ev.t_s)
        self.cycle = int(ev.cycle)
        self.setpoints_kpa = np.asarray(ev.setpoints_kpa, dtype=float)
        self.pressures_kpa = np.asarray(ev.pressures_kpa, dtype=float)
        self.outputs = np.asarray(ev.outputs, dtype=float)
        targets = getattr(ev, "angle_targets_deg", None)
        self.angle_targets_deg = (
            np.full(len(FINGERS), np.nan) if targets is None else np.asarray(targets, dtype=float)
        )
        for name, kpa in zip(CHANNELS, self.pressures_kpa, strict=True):
            if math.isfinite(kpa):  # a failed read is a gap, not a point
                self.history[name].append(float(kpa))

    def _on_Fault(self, ev: Any) -> None:
        self.fault_reason = ev.reason
        where = f" on {ev.channel}" if getattr(ev, "channel", None) else ""
        self._log(ev.t_s, "error", f"FAULT{where}: {ev.reason}")

    def _on_FrameResult(self, ev: Any) -> None:
        self.frames += 1
        self.latency_ms = float(ev.latency_ms)
        if ev.ok:
            self.frames_ok += 1
            self.last_failure = ""
        else:
            self.frames_failed += 1
            self.last_failure = ev.failure
        theta = np.asarray(ev.theta_deg, dtype=float)
        # keep the last known angle of a finger the frame could not see, so the figures do not flicker
        self.theta_deg = np.where(np.isnan(theta), self.theta_deg, theta)

    def _on_Stats(self, ev: Any) -> None:
        self.stats = dict(ev.stats)

    def _on_Log(self, ev: Any) -> None:
        self._log(ev.t_s, str(ev.level).lower(), ev.message)

    def _log(self, t_s: float, level: str, text: str) -> None:
        if self.in_trial:
            line = LogLine(float(t_s), level, text, TRIAL_CLOCK)
        else:
            line = LogLine(self.session_clock() - self.session_t0, level, text, SESSION_CLOCK)
        self.log.append(line)
        self.pending_log.append(line)

    def take_log(self) -> list[LogLine]:
        """The log lines added since the last call."""
        lines, self.pending_log = self.pending_log, []
        return lines

    # -- figures ----------------------------------------------------------------------------------------
    @property
    def link(self) -> dict[str, Any]:
        return dict(self.stats.get("link") or {})

    def link_errors(self) -> int:
        """Failed attempts on the link, every kind together."""
        errors = self.link.get("errors") or {}
        return int(sum(errors.values()))

    def reconstruction_rate(self) -> float:
        """Fraction of camera frames that gave a pose (the runner's count if it has one)."""
        frames = self.stats.get("frames")
        done = self.stats.get("reconstructed")
        if frames:
            return float(done or 0) / float(frames)
        return self.frames_ok / self.frames if self.frames else math.nan
