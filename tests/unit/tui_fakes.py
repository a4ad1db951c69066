"""A scripted stand-in for the controller's runner, for unit and snapshot tests of single TUI widgets.

It keeps the runner's state machine (docs/controller.md) and emits the controller's own events, but runs no
loop and touches no device: the numbers are whatever the test pushes, so screenshots are the same every time.
The proof that the TUI drives a real rig is tests/system/test_tui_pilot.py.
"""

from __future__ import annotations

import queue
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.events import (  # the real event types: only the runner is scripted
    Fault,
    FrameResult,
    Log,
    Mark,
    RunnerState,
    Sample,
    StateChanged,
    Stats,
    StepStarted,
)

__all__ = ["FrameResult", "Log", "Mark", "Stats", "StepStarted"]


@dataclass
class FakeTimeline:
    times_s: np.ndarray
    kpa: np.ndarray
    total_s: float


@dataclass
class FakeTrial:
    name: str
    description: str
    steps: list = field(default_factory=list)


class FakeRunner:
    """Records every call in :attr:`calls`; state changes follow docs/controller.md."""

    def __init__(self) -> None:
        self.state = RunnerState.IDLE
        self.fault_reason: str | None = None
        self.run_dir: Path | None = None
        self.calls: list[tuple[str, Any]] = []
        self.queues: list[queue.Queue] = []
        self.manual: dict[str, float] = {}
        self.t_s = 0.0
        self.clear_ok = True

    def _go(self, state: RunnerState, reason: str = "") -> None:
        previous, self.state = self.state, state
        self.emit(StateChanged(self.t_s, state, previous, reason))

    def emit(self, event: Any) -> None:
        for q in self.queues:
            q.put(event)

    def start_loop(self) -> None:
        self.calls.append(("start_loop", None))

    def load(self, trial: Any) -> None:
        self.calls.append(("load", trial))
        self._go(RunnerState.ARMED, f"loaded {trial.name}")

    def start(self) -> None:
        self.calls.append(("start", None))
        self._go(RunnerState.RUNNING)

    def finish(self, run_dir: Path) -> None:
        """The trial ran to its end and left ``run_dir`` (what the real runner does by itself)."""
        self.run_dir = run_dir
        self._go(RunnerState.DONE, "trial complete")

    def pause(self) -> None:
        self.calls.append(("pause", None))
        self._go(RunnerState.PAUSED, "operator pause")

    def resume(self) -> None:
        self.calls.append(("resume", None))
        self._go(RunnerState.RUNNING)

    def abort(self) -> None:
        self.calls.append(("abort", None))
        self._go(RunnerState.ABORTED, "operator abort")

    def estop(self, reason: str = "operator e-stop") -> None:
        self.calls.append(("estop", reason))
        self.fault_reason = reason
        self.emit(Fault(self.t_s, reason, None))
        self._go(RunnerState.FAULT, reason)

    def clear_fault(self) -> bool:
        self.calls.append(("clear_fault", None))
        if not self.clear_ok:
            return False
        self.fault_reason = None
        self._go(RunnerState.IDLE, "fault cleared")
        return True

    def set_manual(self, channel: str, kpa: float) -> None:
        self.calls.append(("set_manual", (channel, kpa)))
        self.manual[channel] = kpa

    def set_manual_angle(self, finger: str, deg: float | None) -> None:
        self.calls.append(("set_manual_angle", (finger, deg)))

    def subscribe(self, maxsize: int = 1000) -> queue.Queue:
        q: queue.Queue = queue.Queue(maxsize)
        self.queues.append(q)
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        self.queues.remove(q)

    def stats(self) -> dict:
        return {}

    def close(self) -> None:
        self.calls.append(("close", None))

    def names(self) -> list[str]:
        return [name for name, _ in self.calls]


class FakeConnection:
    def __init__(self, runner: FakeRunner | None = None) -> None:
        self.runner = runner or FakeRunner()
        self.closed = False

    def close(self) -> None:
        self.runner.close()
        self.closed = True


def fake_plan(trial: FakeTrial, rig_config: Any) -> FakeTimeline:
    """A ramp-hold-release profile on F1..F4 and a smaller one on the palm, 6 s."""
    t = np.linspace(0.0, 6.0, 121)
    shape = np.clip(np.minimum(t / 2.0, (6.0 - t) / 1.0), 0.0, 1.0)
    kpa = np.zeros((t.size, 9))
    kpa[:, :4] = 120.0 * shape[:, None]
    kpa[:, 4:6] = 80.0 * shape[:, None]
    kpa[:, 6:] = -30.0 * shape[:, None]
    return FakeTimeline(t, kpa, 6.0)


def sample(t_s: float, level: float, cycle: int = 0) -> Sample:
    """Setpoints ``level`` kPa on F1..F4, pressures at 90 % of it, valve outputs 0.1."""
    set_kpa = np.array([level] * 4 + [level * 0.6] * 2 + [-level * 0.2] * 3)
    return Sample(t_s, cycle, set_kpa, set_kpa * 0.9, np.full(9, 0.1))
