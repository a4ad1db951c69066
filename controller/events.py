"""The runner's event stream: frozen dataclasses and a bus whose bounded queues never block the loop.

Every event carries ``t_s``: seconds since the trial's start (or the loop's start before a trial).
Observers (the TUI, the CLI's progress line, tests) :meth:`EventBus.subscribe`; when an observer's queue
is full the oldest event is dropped and counted in :attr:`EventBus.dropped`, so a slow observer loses
history, never stalls the control loop.
"""

from __future__ import annotations

import enum
import queue
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class RunnerState(enum.Enum):
    IDLE = "idle"
    ARMED = "armed"
    RUNNING = "running"
    PAUSED = "paused"
    DONE = "done"
    ABORTED = "aborted"
    FAULT = "fault"


@dataclass(frozen=True)
class Event:
    t_s: float


@dataclass(frozen=True)
class StateChanged(Event):
    state: RunnerState
    previous: RunnerState
    reason: str = ""


@dataclass(frozen=True)
class StepStarted(Event):
    index: int
    kind: str
    description: str


@dataclass(frozen=True)
class Mark(Event):
    name: str


@dataclass(frozen=True)
class Sample(Event):
    """One control cycle (decimated): setpoints, measured pressures and valve outputs, (9,) kPa; the angle
    targets (6,) degrees of the fingers under angle control (NaN: under pressure control; None: none)."""

    cycle: int
    setpoints_kpa: np.ndarray = field(repr=False)
    pressures_kpa: np.ndarray = field(repr=False)
    outputs: np.ndarray = field(repr=False)
    angle_targets_deg: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Fault(Event):
    reason: str
    channel: str | None = None


@dataclass(frozen=True)
class FrameResult(Event):
    """One camera frame's reconstruction: ``theta_deg`` (6,) F1..F6, NaN where unknown."""

    frame: int
    ok: bool
    theta_deg: np.ndarray = field(repr=False)
    failure: str = ""
    latency_ms: float = float("nan")


@dataclass(frozen=True)
class Stats(Event):
    stats: dict[str, Any]


@dataclass(frozen=True)
class Log(Event):
    level: str
    message: str


class EventBus:
    """Fan-out of events to bounded subscriber queues; :meth:`publish` never blocks."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queues: list[queue.Queue[Event]] = []
        self.dropped = 0

    def subscribe(self, maxsize: int = 1000) -> queue.Queue[Event]:
        q: queue.Queue[Event] = queue.Queue(maxsize=max(1, maxsize))
        with self._lock:
            self._queues.append(q)
        return q

    def unsubscribe(self, q: queue.Queue[Event]) -> None:
        with self._lock:
            if q in self._queues:
                self._queues.remove(q)

    def publish(self, event: Event) -> None:
        with self._lock:
            queues = list(self._queues)
        for q in queues:
            while True:
                try:
                    q.put_nowait(event)
                    break
                except queue.Full:
                    try:
                        q.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass
