"""The runner's state machine: what each command and each control cycle does to the trial's state.

States: IDLE → (load) ARMED → (begin) RUNNING ⇄ PAUSED → DONE | ABORTED | FAULT. Every method runs under
the runner's lock, on the loop thread or, while no loop runs, on the caller's
(:class:`controller.runner.TrialRunner` is the thread-safe front: it queues commands and keeps the schedule). One control cycle (:meth:`StateMachine.cycle`):

1. read all nine pressures and check the interlocks (:class:`controller.cycle.ControlCycle`);
2. advance the trial program (:class:`controller.player.ProgramPlayer`) to get the target setpoints; the
   fingers under angle control (the program's angle steps, IDLE's manual angles) get theirs from the angle
   controller (:class:`controller.angle.AngleController`) on the latest poses;
3. shape, control and write them — or, in a vented state, keep the rig vented and feed its watchdog;
4. record the cycle (samples.csv, rerun) and publish a decimated :class:`~controller.events.Sample`.

A trip vents in the cycle that saw it and latches FAULT until :meth:`StateMachine.clear_fault`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller import events as ev
from controller.angle import AngleController, AngleOutput
from controller.control import ChannelController
from controller.cycle import Actuation, ControlCycle, Notice
from controller.errors import ControllerError
from controller.events import EventBus, RunnerState
from controller.finish import finish_run
from controller.player import ProgramPlayer
from controller.program import Action
from controller.safety import Trip
from controller.sync import SampleHistory
from controller.timing import LoopTiming
from controller.trial import ChannelControl, Trial
from hal.config import RigConfig
from kinematics.names import CHANNELS, FINGERS
from vision.frame_record import FrameRecord

if TYPE_CHECKING:  # annotations only: the loop's own process records and sees no camera (start-up time)
    from controller.online import OnlineReconstruction
    from controller.recorder import Recorder

N = len(CHANNELS)
ACTIVE_STATES = (RunnerState.RUNNING, RunnerState.PAUSED)
#: states that end a trial: the run folder closes after the cycle that entered one
FINISHED_STATES = (RunnerState.DONE, RunnerState.ABORTED, RunnerState.FAULT)
#: states that may hold a trial (loaded or running): a fault in one ends it
TRIAL_STATES = (RunnerState.RUNNING, RunnerState.PAUSED, RunnerState.ARMED)


@dataclass(frozen=True)
class MachineSettings:
    """``rate_hz`` of the loop; ``sample_every``: publish every n-th cycle as a Sample event;
    ``trigger_fps``: pulse the rig's trigger at this rate while running; ``truth``: ground truth for the
    summary from the frames' outcomes (simulator). ``hand_off``: where a finished trial's folder is closed
    instead of here, ``hand_off(state, fault_reason, t_end_s, stats)`` (the loop's own process hands it
    to the process that records, :mod:`controller.loop_proc`)."""

    rate_hz: float
    sample_every: int = 1
    trigger_fps: float | None = None
    truth: Callable[[list[FrameRecord]], dict[str, Any]] | None = None
    hand_off: Callable[[RunnerState, str | None, float, dict[str, Any]], None] | None = None
    #: said (a warning) at the start of a trial with angle steps: which laws angle control runs on
    laws_note: str | None = None


def channel_controller(config: RigConfig, trial: Trial | None = None) -> ChannelController:
    """The control law of ``trial`` (pass-through on every channel without one) within the rig's limits."""
    control = trial.control if trial is not None else tuple(ChannelControl() for _ in CHANNELS)
    return ChannelController(control, config.p_min_kpa, config.p_max_kpa)


class StateMachine:
    """The state of the runner and of its trial. ``clock``: ``time.monotonic_ns``; ``in_loop``: whether the
    caller is the loop thread (then everything carries the cycle's time)."""

    def __init__(
        self,
        config: RigConfig,
        io: ControlCycle,
        bus: EventBus,
        history: SampleHistory,
        settings: MachineSettings,
        clock: Callable[[], int],
        in_loop: Callable[[], bool],
        angle: AngleController | None = None,
    ) -> None:
        self.config = config
        self.angle = angle  # None: no angle control (a rig without laws: a unit test's)
        self.io = io
        self.bus = bus
        self.history = history
        self.settings = settings
        self.clock = clock
        self.in_loop = in_loop
        self.timing = LoopTiming()
        self.online: OnlineReconstruction | None = None
        self.state = RunnerState.IDLE
        self.fault_reason: str | None = None
        self.trial: Trial | None = None
        self.program: list[Action] = []
        self.player = ProgramPlayer([])
        self.manual: np.ndarray | None = None  # IDLE's manual setpoints (9,) kPa; None: vented
        self.manual_angles = np.full(len(FINGERS), np.nan)  # IDLE's manual angle targets (6,) deg
        self._last_event_s: float | None = None  # the time of the last event (see _ordered)
        self._last_event_base: int | None = None
        self.pause_requested = False
        self.recorder: Recorder | None = None
        self.run_dir: Path | None = None
        self.summary: dict[str, Any] | None = None
        self.finished = threading.Event()  # set while no run folder is being written
        self.finished.set()
        self.finisher: threading.Thread | None = None
        self.t0_ns = 0  # the trial's start: its time_s zero
        self.loop_t0_ns = 0  # the loop's start: time_s zero outside trials
        self.cycle_index = 0  # the trial's cycles
        self.loop_cycles = 0
        self.angles: dict[str, float] = {}  # the latest reconstructed angles, for wait conditions
        self._cycle_now = 0
        self._trigger_every = 0
        self._last_stats_ns = 0
        self._log_times: dict[str, int] = {}

    # -- commands ------------------------------------------------------------------------------------
    def load(self, trial: Trial, program: list[Action]) -> None:
        if self.state not in (RunnerState.IDLE, RunnerState.DONE, RunnerState.ABORTED, RunnerState.ARMED):
            raise ControllerError(f"cannot load a trial in state {self.state.value}")
        if not self.finished.is_set():
            raise ControllerError("the previous trial is still being written; try again in a moment")
        self.trial = trial
        self.program = program
        self.manual = None
        self.manual_angles[:] = np.nan
        self.set_state(RunnerState.ARMED, f"loaded {trial.name}")

    def request_pause(self) -> None:
        if self.state is RunnerState.RUNNING:
            self.pause_requested = True
            self.log("info", "pause requested: pausing at the next step boundary")

    def resume(self) -> None:
        if self.state is RunnerState.PAUSED:
            self.player.restart_action()
            self.set_state(RunnerState.RUNNING, "resumed")
        elif self.state is RunnerState.RUNNING:
            self.pause_requested = False

    def abort(self, reason: str) -> None:
        if self.state in TRIAL_STATES:
            self.vent()
            self.set_state(RunnerState.ABORTED, reason)
            self.end_trial()
        elif self.state is RunnerState.IDLE:
            self.manual = None
            self.manual_angles[:] = np.nan
            self.vent()

    def close(self) -> None:
        self.vent()
        if self.state in ACTIVE_STATES:
            self.set_state(RunnerState.ABORTED, "runner closed")
            self.end_trial()

    def clear_fault(self) -> bool:
        if self.state is not RunnerState.FAULT:
            return self.state is RunnerState.IDLE
        if not self.finished.is_set():
            return False
        p = self.io.last_kpa
        if not self.io.last_read_ok or p is None:
            return False
        safety = self.io.safety
        if np.any(p > safety.p_max + safety.margin_kpa) or np.any(p < safety.p_min - safety.margin_kpa):
            return False
        self.fault_reason = None
        self.set_state(RunnerState.IDLE, "fault cleared")
        return True

    def set_manual(self, i: int, kpa: float) -> None:
        if self.state is not RunnerState.IDLE:
            raise ControllerError(f"manual setpoints only in IDLE (state is {self.state.value})")
        if self.manual is None:
            self.manual = np.zeros(N)
            self.io.release_vent()
        self.manual[i] = kpa
        if CHANNELS[i] in FINGERS:
            self.manual_angles[FINGERS.index(CHANNELS[i])] = np.nan

    def set_manual_angle(self, k: int, deg: float) -> None:
        """IDLE only: hold finger ``k`` (FINGERS index) at ``deg`` under angle control (NaN: release it
        to the manual pressure it holds)."""
        if self.state is not RunnerState.IDLE:
            raise ControllerError(f"manual angles only in IDLE (state is {self.state.value})")
        if self.angle is None:
            raise ControllerError("this runner has no angle controller (no pressure → angle laws)")
        if self.manual is None:
            self.manual = np.zeros(N)
            self.io.release_vent()
        self.manual_angles[k] = deg

    # -- trial begin / end ----------------------------------------------------------------------------
    def begin(self, recorder: Recorder | None, run_dir: Path | None) -> None:
        """ARMED → RUNNING: reset the trial's counters, prepare the rig (vent released, pump on)."""
        trial = self.trial
        if self.state is not RunnerState.ARMED or trial is None:
            why = f" ({self.fault_reason})" if self.state is RunnerState.FAULT else ""
            raise ControllerError(f"cannot start in state {self.state.value}{why}")
        self.t0_ns = self.now_ns()
        self.cycle_index = 0
        self.timing.reset()
        self.angles = {}
        self.player = ProgramPlayer(self.program)
        self.manual_angles[:] = np.nan
        if self.angle is not None:
            self.angle.reset()
        self.pause_requested = False
        self.io.reset(channel_controller(self.config, trial))
        self.recorder = recorder
        self.run_dir = run_dir
        self.summary = None
        self.finisher = None
        self.finished.clear()
        fps = self.settings.trigger_fps
        self._trigger_every = max(1, round(self.settings.rate_hz / fps)) if fps and self.config.trigger else 0
        for message in self.io.prepare_trial():
            self.log("info", message)
        if self.settings.laws_note and any(a.kind == "angle" for a in self.program):
            self.log("warning", self.settings.laws_note)
        if self.online is not None and recorder is not None:
            self.online.activate(recorder, self.t0_ns)
        self.set_state(RunnerState.RUNNING, f"started {trial.name}")

    def end_trial(self) -> None:
        """A trial reached DONE/ABORTED/FAULT; the finisher closes its folder after this cycle."""
        self.manual = None
        self.manual_angles[:] = np.nan
        if self.recorder is None:
            self.finished.set()

    def start_finisher(self, stats: dict[str, Any]) -> None:
        """Close the run folder in a thread of its own: the camera's last frames, then summary.json."""
        recorder, online, state = self.recorder, self.online, self.state
        assert recorder is not None
        t_end = (self.clock() - self.t0_ns) / 1e9
        self.recorder = None
        if self.settings.hand_off is not None:
            self.settings.hand_off(state, self.fault_reason, t_end, stats)
            self.finished.set()
            return
        fault_reason = self.fault_reason

        def finish() -> None:
            try:
                self.summary = finish_run(
                    recorder,
                    online,
                    self.settings.truth,
                    state=state,
                    fault_reason=fault_reason,
                    t_end_s=t_end,
                    rate_hz=self.settings.rate_hz,
                    stats=stats,
                )
            finally:
                self.finished.set()

        self.finisher = threading.Thread(target=finish, name="controller-finish", daemon=True)
        self.finisher.start()

    # -- one control cycle -----------------------------------------------------------------------------
    def cycle_started(self, now: int) -> None:
        """A cycle starts at ``now`` (ns): the commands run before it carry its time."""
        self.loop_cycles += 1
        self._cycle_now = now

    def cycle(self, now: int, dt: float, stats: Callable[[], dict[str, Any]]) -> None:
        """The cycle at ``now`` (ns), ``dt`` s after the previous one; ``stats`` for the Stats event."""
        running = self.state in ACTIVE_STATES
        reading = self.io.read(now)
        self.notify(reading.notices)
        t_s = (now - (self.t0_ns if running else self.loop_t0_ns)) / 1e9
        target = self._target(t_s, reading.kpa)
        self._angles(now, dt, target, reading.kpa)
        if reading.trip is not None and self.state is not RunnerState.FAULT:
            self.trip(reading.trip)
        act = self.io.actuate(target, reading.measured, dt, regulate=running, vented=not self.pressurised())
        self.notify(act.notices)
        if act.trip is not None:
            self.trip(act.trip)
        if running and self._trigger_every and self.cycle_index % self._trigger_every == 0:
            self.notify(self.io.pulse_trigger())
        self._record(now, t_s, running, reading.measured, act, stats)

    def pressurised(self) -> bool:
        """Whether the rig is meant to hold pressure now: a trial running or paused, or IDLE's manual
        setpoints (every other state keeps it vented)."""
        return self.state in ACTIVE_STATES or (self.state is RunnerState.IDLE and self.manual is not None)

    def _target(self, t_s: float, p: np.ndarray | None) -> np.ndarray:
        """This cycle's target setpoints (9,) kPa: the program's, IDLE's manual ones, or zero."""
        if self.state is RunnerState.RUNNING:
            self._play(t_s, p)
        if self.state in ACTIVE_STATES:
            return self.player.target
        if self.state is RunnerState.IDLE and self.manual is not None:
            return self.manual
        return np.zeros(N)

    def _angle_targets(self) -> np.ndarray:
        """The angle targets (6,) deg now: the program's, IDLE's manual ones; NaN: pressure control."""
        if self.state in ACTIVE_STATES:
            return self.player.angle_target.copy()
        if self.state is RunnerState.IDLE and self.manual is not None:
            return self.manual_angles.copy()
        return np.full(len(FINGERS), np.nan)

    def _angles(self, now: int, dt: float, target: np.ndarray, p: np.ndarray | None) -> None:
        """The fingers under angle control: their pressures into ``target`` (the player's or the manual
        setpoints, so they hold them when control ends); notes logged and recorded; a vision loss trips."""
        if self.angle is None:
            return
        closed = self.state in ACTIVE_STATES  # IDLE's manual angles: feed-forward (no frames outside trials)
        out: AngleOutput = self.angle.update(now, dt, self._angle_targets(), target, p, closed)
        for k, kpa in enumerate(out.kpa):
            if np.isfinite(kpa):
                target[CHANNELS.index(FINGERS[k])] = kpa
        for note in out.notes:
            self.log("warning" if note.kind in ("blocked", "pose-hold", "ratio") else "info", note.message)
            if self.recorder is not None:
                self.recorder.event(self.now_s(), "angle", f"{note.finger}:{note.kind}", note.message)
        if out.trip is not None and self.state is not RunnerState.FAULT:
            self.trip(Trip(out.trip))

    def _play(self, t_s: float, p: np.ndarray | None) -> None:
        estimates = self.angle.estimates(self.player.target) if self.angle is not None else None
        out = self.player.step(t_s, p, self.angles, self.pause_requested, estimates)
        label = ""
        for e in out.events:
            if isinstance(e, ev.Log):
                self.log(e.level, e.message)
                continue
            self.bus.publish(e)
            if isinstance(e, ev.StepStarted):
                label = self.program[e.index].step.label
                if self.recorder is not None:
                    self.recorder.event(e.t_s, "step", f"{label}:{e.kind}", e.description)
            elif isinstance(e, ev.Mark) and self.recorder is not None:
                self.recorder.event(e.t_s, "mark", e.name, f"step {label}")
        if out.trip is not None:
            self.trip(out.trip)
        elif out.done:
            self.vent()
            self.set_state(RunnerState.DONE, "trial complete")
            self.end_trial()
        elif out.paused:
            self.pause_requested = False
            self.set_state(RunnerState.PAUSED, "paused at step boundary")

    def _record(
        self,
        now: int,
        t_s: float,
        running: bool,
        measured: np.ndarray,
        act: Actuation,
        stats: Callable[[], dict[str, Any]],
    ) -> None:
        cmd, outputs = act.command, act.outputs
        self.history.append(now, cmd.copy(), measured.copy())
        if self.recorder is not None and (running or self.state in FINISHED_STATES):
            self.recorder.sample(
                self.cycle_index, t_s, self.state, cmd.copy(), measured.copy(), outputs.copy()
            )
        if self.loop_cycles % self.settings.sample_every == 0:
            a = self._angle_targets()
            targets = a if np.isfinite(a).any() else None
            self.bus.publish(
                ev.Sample(t_s, self.cycle_index, cmd.copy(), measured.copy(), outputs.copy(), targets)
            )
        if now - self._last_stats_ns >= 1_000_000_000:
            self._last_stats_ns = now
            self.bus.publish(ev.Stats(t_s, stats()))
        if running:
            self.cycle_index += 1
        # a finished trial's recording closes after its last cycle is recorded
        if self.recorder is not None and self.state in FINISHED_STATES and self.finisher is None:
            self.start_finisher(stats())

    # -- faults and venting --------------------------------------------------------------------------
    def trip(self, trip: Trip, announced: bool = False) -> None:
        """Vent in this cycle, latch FAULT (``announced``: its Fault event is already published)."""
        # stamped when it was detected: on a lost link the vent's own attempts (every path is tried, each
        # waiting out the link's budget) would otherwise add their time to the fault's
        detected_s = self.now_s(real=True)
        self.vent()
        self.enter_fault(trip, announced, detected_s)

    def enter_fault(self, trip: Trip, announced: bool = False, detected_s: float | None = None) -> None:
        """Latch FAULT: one Fault event, one log line and one events.csv row per fault; nothing while it
        stays latched. ``detected_s``: when it was seen (default now)."""
        if self.state is RunnerState.FAULT:
            return
        was_in_trial = self.state in TRIAL_STATES
        self.io.withhold_watchdog()  # retries and reconnections must not feed it (docs/safety.md)
        self.fault_reason = trip.reason
        # the moment it was detected, not the start of the cycle that saw it: a read that waited out the
        # link's timeout shows its wait here
        t_s = self._ordered(self.now_s(real=True) if detected_s is None else detected_s)
        if not announced:
            self.bus.publish(ev.Fault(t_s, trip.reason, trip.channel))
        if self.recorder is not None:
            self.recorder.event(t_s, "fault", trip.channel or "runner", trip.reason)
        self.set_state(RunnerState.FAULT, trip.reason)
        self.manual = None
        self.manual_angles[:] = np.nan
        if was_in_trial:
            self.end_trial()

    def vent(self) -> None:
        self.notify(self.io.vent())

    # -- time, state and log events --------------------------------------------------------------------
    def now_ns(self) -> int:
        # inside a cycle, everything that cycle does carries the cycle's time
        return self._cycle_now if self.in_loop() else self.clock()

    def now_s(self, real: bool = False) -> float:
        """Seconds since the trial's start (while one runs or is being recorded), else the loop's."""
        now = self.clock() if real else self.now_ns()
        if self.state in ACTIVE_STATES or self.recorder is not None:
            return (now - self.t0_ns) / 1e9
        return (now - self.loop_t0_ns) / 1e9

    def set_state(self, state: RunnerState, reason: str = "") -> None:
        previous = self.state
        if state is previous:
            return
        self.state = state
        t_s = self._ordered(self.now_s())
        self.bus.publish(ev.StateChanged(t_s, state, previous, reason))
        if self.recorder is not None:
            self.recorder.event(t_s, "state", state.value, reason)

    def _ordered(self, t_s: float) -> float:
        """``t_s``, or the last event's time if that is later: a fault is stamped when it was detected,
        inside its cycle, and what the cycle does after it happened after it (events.csv in time order)."""
        base = self.t0_ns if self.state in ACTIVE_STATES or self.recorder is not None else self.loop_t0_ns
        if self._last_event_s is not None and self._last_event_base == base:
            t_s = max(t_s, self._last_event_s)
        self._last_event_s, self._last_event_base = t_s, base
        return t_s

    def log(self, level: str, message: str) -> None:
        t_s = self._ordered(self.now_s())
        self.bus.publish(ev.Log(t_s, level, message))
        if self.recorder is not None and level in ("info", "warning"):
            self.recorder.event(t_s, "info", "log", message)

    def notify(self, notices: list[Notice], every_s: float = 1.0) -> None:
        """Log the cycle's problems, each repeating one (a read failing every cycle) once per ``every_s``."""
        for notice in notices:
            now = self.now_ns()
            last = self._log_times.get(notice.key)
            if last is None or now - last >= every_s * 1e9:
                self._log_times[notice.key] = now
                self.log("info", notice.message)
