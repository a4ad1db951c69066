"""The program player: steps a compiled trial (a list of :class:`controller.program.Action`) through time.

No threads, no rig, no clock of its own: the caller hands it the trial time, the measured pressures and
the latest reconstructed angles once per control cycle and gets back the target setpoints, (9,) kPa in
:data:`kinematics.names.CHANNELS` order, and what happened (steps started, marks passed, waits met). A
set or ramp interpolates linearly from the target at its start; a hold keeps the target; a wait holds
until its condition is met or its timeout passes. An angle step moves the fingers' angle targets
(:attr:`ProgramPlayer.angle_target`, (6,) degrees, NaN for a finger under pressure control) the same way,
from the finger's previous angle target, else its latest reconstructed θ, else at once; the caller turns
them into pressures (:mod:`controller.angle`) and writes those back into :attr:`ProgramPlayer.target`, so a
later set or ramp starts from the pressure the finger holds. A set or ramp naming a finger's channel hands
it back to pressure control. Zero-time actions (marks, instant sets, met waits)
complete in the same cycle. The step boundary, where a pause takes effect, is the end of an action.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from controller import events as ev
from controller.program import Action
from controller.safety import Trip
from kinematics.names import CHANNELS, FINGERS

#: The zero-time actions one cycle may run, so a program of only marks cannot spin one cycle for ever.
MAX_ACTIONS_PER_CYCLE = 1000


@dataclass
class PlayerOutput:
    """One cycle of the program: ``target`` (9,) kPa; ``events`` in the order they happened
    (:class:`~controller.events.StepStarted`, :class:`~controller.events.Mark`, :class:`~controller.events.Log`);
    ``trip`` when a wait timed out with ``on_timeout = "fault"``; ``done`` when the last action finished;
    ``paused`` when it stopped at a step boundary because a pause was asked for."""

    target: np.ndarray
    events: list[ev.Event] = field(default_factory=list)
    trip: Trip | None = None
    done: bool = False
    paused: bool = False


class ProgramPlayer:
    """Plays ``program`` from its first action, starting from all-zero targets."""

    def __init__(self, program: list[Action]) -> None:
        self.program = program
        self.index = 0  # the current action
        self.target = np.zeros(len(CHANNELS))  # (9,) kPa, held between cycles
        self._started = False
        self._t0 = 0.0
        self._from = np.zeros(len(CHANNELS))
        self._to = np.zeros(len(CHANNELS))
        self.angle_target = np.full(len(FINGERS), np.nan)  # (6,) degrees; NaN: pressure control
        self._angle_from = self.angle_target.copy()
        self._angle_to = self.angle_target.copy()
        self._estimate: Mapping[str, float] = {}

    @property
    def finished(self) -> bool:
        return self.index >= len(self.program)

    def restart_action(self) -> None:
        """Start the current action afresh at the next :meth:`step` (after a pause)."""
        self._started = False

    def step(
        self,
        t_s: float,
        pressures_kpa: np.ndarray | None,
        angles_deg: Mapping[str, float] | None = None,
        pause_at_boundary: bool = False,
        estimate_deg: Mapping[str, float] | None = None,
    ) -> PlayerOutput:
        """Advance to ``t_s`` (s since the trial started). ``pressures_kpa`` (9,) or None (no reading);
        ``angles_deg`` by signal name (``F1_theta_deg``, ...); ``pause_at_boundary``: stop at the next
        step boundary and report ``paused``; ``estimate_deg``: where an angle ramp of a finger without a
        previous angle target starts when no pose is known (by signal name, e.g. the law's θ at the held
        pressure)."""
        out = PlayerOutput(self.target)
        angles = angles_deg or {}
        self._estimate = estimate_deg or {}
        for _ in range(MAX_ACTIONS_PER_CYCLE):
            if self.finished:
                out.done = True
                break
            action = self.program[self.index]
            if not self._started:
                self._start(action, t_s, out.events, angles)
            if not self._run(action, t_s - self._t0, pressures_kpa, angles, out):
                break
            self.index += 1
            self._started = False
            if pause_at_boundary:
                out.paused = True
                break
        out.target = self.target
        return out

    def _start(self, action: Action, t_s: float, events: list[ev.Event], angles: Mapping[str, float]) -> None:
        self._started = True
        self._t0 = t_s
        self._from = self.target.copy()
        self._to = self.target.copy()
        for name, kpa in action.step.pressures_kpa.items():
            self._to[CHANNELS.index(name)] = kpa
            if name in FINGERS:  # back to pressure control, from the pressure it holds
                self.angle_target[FINGERS.index(name)] = math.nan
        self._angle_from = self.angle_target.copy()
        self._angle_to = self.angle_target.copy()
        for name, deg in action.step.angles_deg.items():
            k = FINGERS.index(name)
            if not math.isfinite(self._angle_from[k]):
                key = f"{name}_theta_deg"
                self._angle_from[k] = angles.get(key, self._estimate.get(key, deg))
            self._angle_to[k] = deg
        events.append(ev.StepStarted(t_s, action.index, action.kind, action.describe()))
        if action.kind == "mark":
            events.append(ev.Mark(t_s, action.step.name))

    def _run(
        self,
        action: Action,
        elapsed: float,
        p: np.ndarray | None,
        angles: Mapping[str, float],
        out: PlayerOutput,
    ) -> bool:
        """Run ``action`` ``elapsed`` s after its start; whether it is finished."""
        kind = action.kind
        if kind in ("set", "ramp"):
            if action.duration_s <= 0:
                self.target = self._to.copy()
                return True
            f = min(max(elapsed / action.duration_s, 0.0), 1.0)
            self.target = self._from + (self._to - self._from) * f
            return elapsed >= action.duration_s
        if kind == "angle":
            f = min(max(elapsed / action.duration_s, 0.0), 1.0) if action.duration_s > 0 else 1.0
            self.angle_target = self._angle_from + (self._angle_to - self._angle_from) * f
            return elapsed >= action.duration_s
        if kind == "hold":
            return elapsed >= action.duration_s
        if kind == "wait":
            return self._wait(action, elapsed, p, angles, out)
        return True  # a mark

    def _wait(
        self,
        action: Action,
        elapsed: float,
        p: np.ndarray | None,
        angles: Mapping[str, float],
        out: PlayerOutput,
    ) -> bool:
        step = action.step
        cond = step.condition
        assert cond is not None
        t_s = self._t0 + elapsed
        if cond.holds(signal(cond.signal, p, angles)):
            out.events.append(ev.Log(t_s, "info", f"step {step.label}: {cond} after {elapsed:.2f} s"))
            return True
        if elapsed < step.timeout_s:
            return False
        if step.on_timeout == "continue":
            out.events.append(
                ev.Log(t_s, "info", f"step {step.label}: {cond} not met in {step.timeout_s:g} s")
            )
            return True
        out.trip = Trip(f"step {step.label}: {cond} not met within {step.timeout_s:g} s")
        return False


def signal(name: str, pressures_kpa: np.ndarray | None, angles_deg: Mapping[str, float]) -> float:
    """The value of a wait condition's signal: ``{C}_pressure_kpa`` from the reading, an angle from
    ``angles_deg``; NaN when there is none (a condition on NaN does not hold)."""
    if name.endswith("_pressure_kpa"):
        if pressures_kpa is None:
            return math.nan
        return float(pressures_kpa[CHANNELS.index(name.split("_", 1)[0])])
    return angles_deg.get(name, math.nan)
