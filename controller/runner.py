"""The trial runner: a state machine around a fixed-rate control loop; the only place that waits or sleeps.

States: IDLE → (load) ARMED → (start) RUNNING ⇄ PAUSED → DONE | ABORTED | FAULT. One loop thread, at
``rate_hz`` on an absolute schedule (``time.monotonic_ns``), does per cycle:

1. run queued commands (start, pause, abort, e-stop, ... from any thread);
2. read all nine pressures (a failed read is a missing reading; a lost link trips at once);
3. check the interlocks (:class:`controller.safety.SafetyMonitor`): over/under-pressure, sensor timeout;
4. advance the trial program (ramps, holds, waits, marks) to get the target setpoints;
5. shape them (limits, slew), compute outputs (pass-through or PID, :mod:`controller.control`);
6. write the outputs — which feeds the device watchdog — or, in a vented state, keep the rig vented and
   feed the watchdog;
7. record the cycle (samples.csv, rerun) and publish a decimated :class:`~controller.events.Sample`.

A trip vents every channel in the cycle that saw it and latches FAULT until :meth:`TrialRunner.clear_fault`.
Every way out of a trial — done, abort, fault, an exception in the loop, :meth:`close` — ends vented.
The camera pipeline (:mod:`controller.online`) runs beside the loop and never blocks it.
"""

from __future__ import annotations

import collections
import contextlib
import math
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np

from controller import events as ev
from controller.control import ChannelController
from controller.errors import ControllerError, TrialError
from controller.events import EventBus, RunnerState
from controller.program import Action, compile_program
from controller.recorder import Recorder
from controller.safety import LoopWatchdog, SafetyMonitor, Trip
from controller.sync import SampleHistory
from controller.trial import ChannelControl, Trial
from kinematics.names import CHANNELS, FINGERS, PALM
from vision.frame_record import FrameRecord

N = len(CHANNELS)
VENTED_STATES = (
    RunnerState.IDLE,
    RunnerState.ARMED,
    RunnerState.DONE,
    RunnerState.ABORTED,
    RunnerState.FAULT,
)
FINISHED_STATES = (RunnerState.DONE, RunnerState.ABORTED, RunnerState.FAULT)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "trial"


class TrialRunner:
    """Runs trials on a connected rig. See ``docs/controller.md`` (and the module docstring).

    ``rig``: a :class:`hal.Rig`; ``rig_config``: its :class:`hal.RigConfig`. ``camera``: a
    :class:`hal.camera.FrameSource` (or None); ``reconstructor``: a :class:`vision.reconstruct.Reconstructor`
    (None: frames are recorded without reconstruction). ``out_dir``: where run folders are made
    (None: no recording). ``trigger_fps``: pulse the rig's trigger output at this rate while a trial runs.
    ``truth``: a callable ``(outcomes) -> dict`` giving ground-truth figures for the summary (simulator).
    """

    def __init__(
        self,
        rig: Any,
        rig_config: Any,
        trial: Trial | None = None,
        *,
        rate_hz: float | None = None,
        camera: Any = None,
        reconstructor: Any = None,
        calib: Any = None,
        out_dir: str | Path | None = "runs",
        clock: Callable[[], int] = time.monotonic_ns,
        sample_event_hz: float = 20.0,
        margin_kpa: float = 5.0,
        loop_watchdog_s: float = 0.25,
        trigger_fps: float | None = None,
        truth: Callable[[list], dict[str, Any]] | None = None,
        image_every: int = 1,
        frame_queue: int = 1,
        flush_interval_s: float = 0.2,
    ) -> None:
        self.rig = rig
        self.config = rig_config
        self.clock = clock
        rate = rate_hz or (trial.rate_hz if trial else None) or rig_config.control_rate_hz or 100.0
        if not 1.0 <= rate <= 2000.0:
            raise ControllerError(f"control rate {rate:g} Hz is outside 1..2000 Hz")
        self.rate_hz = float(rate)
        self.camera = camera
        self.reconstructor = reconstructor
        self.calib = calib if calib is not None else getattr(reconstructor, "calib", None)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.sample_every = max(1, round(self.rate_hz / sample_event_hz))
        self.trigger_fps = trigger_fps
        self.truth = truth
        self.image_every = image_every
        self.frame_queue = frame_queue
        self.flush_interval_s = flush_interval_s
        self.safety = SafetyMonitor(rig_config, margin_kpa=margin_kpa)
        self.bus = EventBus()
        self.history = SampleHistory(capacity=max(256, int(self.rate_hz * 4)))
        self._watchdog = LoopWatchdog(loop_watchdog_s, self._loop_stalled)
        self._state = RunnerState.IDLE
        self.fault_reason: str | None = None
        self._lock = threading.RLock()
        self._commands: collections.deque[tuple[Callable[[], Any], Future]] = collections.deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._trial: Trial | None = None
        self._program: list[Action] = []
        self._controller = ChannelController(
            tuple(ChannelControl() for _ in CHANNELS), rig_config.p_min_kpa, rig_config.p_max_kpa
        )
        self._recorder: Recorder | None = None
        self._online: Any = None
        self.run_dir: Path | None = None
        self._finished = threading.Event()
        self._finished.set()
        self._ticker = threading.Event()  # never set: a wait with a timeout
        self._finisher: threading.Thread | None = None
        self.summary: dict[str, Any] | None = None
        # loop state (loop thread only)
        self._cmd = np.zeros(N)  # shaped command setpoints
        self._target = np.zeros(N)  # the program's target before shaping
        self._manual: np.ndarray | None = None
        self._vent_ok = False
        self._pause_requested = False
        self._action_i = 0
        self._action_t0 = 0.0
        self._action_start = np.zeros(N)
        self._action_target = np.zeros(N)
        self._action_started = False
        self._t0_ns = 0
        self._loop_t0_ns = 0
        self._cycle = 0
        self._loop_cycles = 0
        self._cycle_now = 0
        self._last_p: np.ndarray | None = None
        self._last_read_ok = False
        self._angles: dict[str, float] = {}
        self._trigger_every = 0
        self._lateness_ns: list[int] = []
        self._late = 0
        self._overruns = 0
        self._last_stats_ns = 0
        self._cycle_times: collections.deque[int] = collections.deque(maxlen=200)
        self._faults: list[dict[str, Any]] = []
        self._link_errors = 0
        self._log_times: dict[str, int] = {}
        if trial is not None:
            self.load(trial)

    # -- public API: state and observers --------------------------------------------------------
    @property
    def state(self) -> RunnerState:
        return self._state

    @property
    def t0_ns(self) -> int:
        """``time.monotonic_ns()`` at the current (or last) trial's start: ``time_s`` zero."""
        return self._t0_ns

    @property
    def trial(self) -> Trial | None:
        return self._trial

    def subscribe(self, maxsize: int = 1000):
        return self.bus.subscribe(maxsize)

    def unsubscribe(self, q) -> None:
        self.bus.unsubscribe(q)

    def stats(self) -> dict[str, Any]:
        times = list(self._cycle_times)
        rate = (len(times) - 1) / ((times[-1] - times[0]) / 1e9) if len(times) > 2 else 0.0
        lat = np.array(self._lateness_ns, dtype=float) / 1e6 if self._lateness_ns else np.zeros(0)
        online = self._online.stats if self._online is not None else None
        try:
            link = self.rig.link_stats()
        except Exception as exc:  # a stats call must never raise into an observer
            link = {"error": str(exc)}
        return {
            "rate_hz": self.rate_hz,
            "cycle_rate_hz": rate,
            "cycles": self._cycle,
            "loop_cycles": self._loop_cycles,
            "late_cycles": self._late,
            "overruns": self._overruns,
            "within_1ms": float(np.mean(np.abs(lat) <= 1.0)) if lat.size else None,
            "lateness_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
            "link": link,
            "link_errors": self._link_errors,
            "frames": online.frames if online else 0,
            "reconstructed": online.reconstructed if online else 0,
            "dropped_frames": online.dropped if online else 0,
            "fps": self._fps(),
            "events_dropped": self.bus.dropped,
        }

    def _fps(self) -> float:
        if self._online is None or self._state not in (RunnerState.RUNNING, RunnerState.PAUSED):
            return 0.0
        t = (self.clock() - self._t0_ns) / 1e9
        return self._online.stats.frames / t if t > 0 else 0.0

    # -- public API: commands (any thread) -------------------------------------------------------
    def start_loop(self) -> None:
        """Start the control loop (IDLE, vented, reading pressures). Idempotent."""
        if self._closed:
            raise ControllerError("the runner is closed; make a new one")
        if self._thread is not None:
            return
        self._loop_t0_ns = self.clock()
        self._thread = threading.Thread(target=self._loop, name="controller-loop", daemon=True)
        self._thread.start()
        self._watchdog.start()
        if self.camera is not None:
            from controller.online import OnlineReconstruction

            # the camera and recorder threads hold the GIL in short bursts; a short switch interval lets
            # the loop thread take it within ~0.5 ms of waking instead of the default 5 ms
            sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))

            self._online = OnlineReconstruction(
                self.camera, self.reconstructor, self.history, self._frame_done, self.calib, self.frame_queue
            )
            self._online.start()

    def load(self, trial: Trial) -> None:
        """IDLE/DONE/ABORTED → ARMED; the trial is validated against the rig (raises :class:`TrialError`)."""
        trial.validate(self.config)
        program = compile_program(trial)
        trial.check_waits(online=self.camera is not None and self.reconstructor is not None)
        self._finished.wait(30.0)  # the previous run folder is closing; let it finish first

        def do() -> None:
            if self._state not in (
                RunnerState.IDLE,
                RunnerState.DONE,
                RunnerState.ABORTED,
                RunnerState.ARMED,
            ):
                raise ControllerError(f"cannot load a trial in state {self._state.value}")
            if not self._finished.is_set():
                raise ControllerError("the previous trial is still being written; try again in a moment")
            self._trial = trial
            self._program = program
            self._manual = None
            self._set_state(RunnerState.ARMED, f"loaded {trial.name}")

        self._run_command(do)

    def start(self) -> Path | None:
        """ARMED → RUNNING. Opens the run folder; returns it (None without ``out_dir``)."""
        if self._thread is None:
            self.start_loop()
        if self._state is not RunnerState.ARMED or self._trial is None:
            raise ControllerError(f"cannot start in state {self._state.value}; load a trial first")
        trial = self._trial
        recorder = None
        run_dir = None
        if self.out_dir is not None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = self.out_dir / f"{stamp}-{_slug(trial.name)}"
            k = 1
            while run_dir.exists():
                k += 1
                run_dir = self.out_dir / f"{stamp}-{_slug(trial.name)}-{k}"
            recorder = Recorder(
                run_dir,
                trial=trial,
                rig=self.config,
                calib=self.calib,
                flush_interval_s=self.flush_interval_s,
                image_every=self.image_every,
            ).open()

        def do() -> None:
            if self._state is not RunnerState.ARMED:
                why = f" ({self.fault_reason})" if self._state is RunnerState.FAULT else ""
                raise ControllerError(f"cannot start in state {self._state.value}{why}")
            self._begin_trial(trial, recorder, run_dir)

        try:
            self._run_command(do)
        except BaseException:
            if recorder is not None:
                recorder.close({"final_state": "not started"})
            raise
        return run_dir

    def pause(self) -> None:
        """RUNNING → PAUSED at the next step boundary (setpoints held)."""
        self._run_command(self._do_pause)

    def _do_pause(self) -> None:
        if self._state is RunnerState.RUNNING:
            self._pause_requested = True
            self._log("info", "pause requested: pausing at the next step boundary")

    def resume(self) -> None:
        def do() -> None:
            if self._state is RunnerState.PAUSED:
                self._action_started = False
                self._set_state(RunnerState.RUNNING, "resumed")
            elif self._state is RunnerState.RUNNING:
                self._pause_requested = False

        self._run_command(do)

    def abort(self, reason: str = "aborted by operator") -> None:
        """→ ABORTED and vent (from any running state)."""

        def do() -> None:
            if self._state in (RunnerState.RUNNING, RunnerState.PAUSED, RunnerState.ARMED):
                self._vent()
                self._set_state(RunnerState.ABORTED, reason)
                self._end_trial()
            elif self._state is RunnerState.IDLE:
                self._manual = None
                self._vent()

        self._run_command(do)

    def estop(self, reason: str = "operator e-stop") -> None:
        """Vent now (within one cycle) and latch FAULT with ``reason``."""
        if self._thread is None or not self._thread.is_alive():
            self._vent_direct()
            with self._lock:
                self._enter_fault(Trip(reason))
            return
        self._run_command(lambda: self._trip(Trip(reason)))

    def clear_fault(self) -> bool:
        """FAULT → IDLE if the cause is gone (link up, pressures back within limits); returns whether it did."""

        self._finished.wait(30.0)

        def do() -> bool:
            if self._state is not RunnerState.FAULT:
                return self._state is RunnerState.IDLE
            if not self._finished.is_set():
                return False
            p = self._last_p
            if not self._last_read_ok or p is None:
                return False
            if np.any(p > self.safety.p_max + self.safety.margin_kpa) or np.any(
                p < self.safety.p_min - self.safety.margin_kpa
            ):
                return False
            self.fault_reason = None
            self._set_state(RunnerState.IDLE, "fault cleared")
            return True

        return bool(self._run_command(do))

    def set_manual(self, channel: str, kpa: float) -> None:
        """IDLE only: hold ``channel`` at ``kpa`` (ValueError beyond its limits or for an unknown channel)."""
        if channel not in CHANNELS:
            raise ValueError(f"unknown channel {channel!r}; channels are {', '.join(CHANNELS)}")
        i = CHANNELS.index(channel)
        lo, hi = self.safety.p_min[i], self.safety.p_max[i]
        if not (math.isfinite(kpa) and lo <= kpa <= hi):
            raise ValueError(f"{channel} = {kpa} kPa is outside its limits [{lo:g}, {hi:g}] kPa")

        def do() -> None:
            if self._state is not RunnerState.IDLE:
                raise ControllerError(f"manual setpoints only in IDLE (state is {self._state.value})")
            if self._manual is None:
                self._manual = np.zeros(N)
                self._release_vent()
            self._manual[i] = kpa

        self._run_command(do)

    def wait(self, timeout_s: float | None = None, states: tuple[RunnerState, ...] = FINISHED_STATES) -> bool:
        """Block the caller until the runner is in one of ``states`` and the run folder is written."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not (self._state in states and (self._state not in FINISHED_STATES or self._finished.is_set())):
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self._ticker.wait(0.02)
        return True

    def close(self) -> None:
        """Stop the loop, vent, finish the recording. Idempotent; from any thread."""
        if self._closed:
            return
        if self._thread is not None and self._thread.is_alive():
            with contextlib.suppress(Exception):
                self._run_command(self._close_in_loop, timeout_s=2.0)
        self._closed = True
        self._stop.set()
        if self._thread is not None and threading.current_thread() is not self._thread:
            self._thread.join(5.0)
        self._watchdog.stop()
        self._vent_direct()
        if self._finisher is not None:
            self._finisher.join(60.0)
        if self._online is not None:
            self._online.stop()

    def _close_in_loop(self) -> None:
        if self._state in (RunnerState.RUNNING, RunnerState.PAUSED):
            self._vent()
            self._set_state(RunnerState.ABORTED, "runner closed")
            self._end_trial()
        else:
            self._vent()

    # -- commands plumbing --------------------------------------------------------------------------
    def _run_command(self, fn: Callable[[], Any], timeout_s: float = 5.0) -> Any:
        alive = self._thread is not None and self._thread.is_alive()
        if not alive or threading.current_thread() is self._thread:
            with self._lock:
                return fn()
        future: Future = Future()
        self._commands.append((fn, future))
        return future.result(timeout_s)

    def _drain_commands(self) -> None:
        while self._commands:
            fn, future = self._commands.popleft()
            try:
                future.set_result(fn())
            except BaseException as exc:  # handed back to the caller's thread
                future.set_exception(exc)

    # -- the loop -------------------------------------------------------------------------------------
    def _loop(self) -> None:
        period_ns = int(1e9 / self.rate_hz)
        next_ns = self.clock()
        previous: int | None = None
        try:
            self._vent()
            while not self._stop.is_set():
                now = self.clock()
                if now < next_ns:
                    # the one sleep of the controller: until this cycle's scheduled start
                    self._stop.wait((next_ns - now) / 1e9)
                    now = self.clock()
                lateness = now - next_ns
                if self._state in (RunnerState.RUNNING, RunnerState.PAUSED):
                    self._lateness_ns.append(lateness)
                    if abs(lateness) > 1_000_000:
                        self._late += 1
                # the real interval, so slew limits and the PID's integral follow the clock after a late
                # cycle; capped so one stall cannot allow a large step
                dt = min(now - previous, 2 * period_ns) / 1e9 if previous is not None else period_ns / 1e9
                previous = now
                self._cycle_times.append(now)
                with self._lock:
                    self._cycle_once(now, dt)
                self._watchdog.kick()
                next_ns += period_ns
                after = self.clock()
                if after - next_ns > period_ns:  # fell more than a cycle behind: skip, do not burst
                    missed = (after - next_ns) // period_ns
                    self._overruns += int(missed)
                    next_ns += missed * period_ns
        except Exception as exc:  # the loop must never die leaving pressure in the hand
            self._vent_direct()
            with self._lock:
                self._enter_fault(Trip(f"control loop crashed: {type(exc).__name__}: {exc}"))
                self._log("error", "".join(traceback.format_exception(exc)))
                if self._recorder is not None and self._finisher is None:
                    self._start_finisher()
        finally:
            self._vent_direct()

    def _cycle_once(self, now: int, dt: float) -> None:
        from hal.errors import HalError, LinkLost

        self._loop_cycles += 1
        self._cycle_now = now
        self._drain_commands()
        running = self._state in (RunnerState.RUNNING, RunnerState.PAUSED)
        # 2. read
        p: np.ndarray | None
        trip: Trip | None = None
        try:
            sample = self.rig.read_pressures()
            p = np.asarray(sample.kpa, dtype=float)
            self._last_read_ok = True
        except (LinkLost, OSError) as exc:  # OSError: a socket error the driver did not classify
            p = None
            self._last_read_ok = False
            self._link_errors += 1
            trip = Trip(f"link lost: {exc}")
        except HalError as exc:
            p = None
            self._last_read_ok = False
            self._link_errors += 1
            self._log_limited("read", f"pressure read failed: {exc}")
        if p is not None:
            self._last_p = p
        # 3. interlocks
        check = self.safety.reading(now, p)
        trip = trip or check
        # 4. program
        t_s = (now - self._t0_ns) / 1e9 if running else (now - self._loop_t0_ns) / 1e9
        if self._state is RunnerState.RUNNING:
            self._advance(t_s, p)
        if self._state in (RunnerState.RUNNING, RunnerState.PAUSED):
            target = self._target
        elif self._state is RunnerState.IDLE and self._manual is not None:
            target = self._manual
        else:
            target = np.zeros(N)
        # 5. shape, control
        self._cmd = self.safety.shape(target, self._cmd, dt)
        measured = p if p is not None else np.full(N, np.nan)
        outputs = self._controller.update(self._cmd, measured, dt) if running else self._cmd.copy()
        # 6. trip or write
        if trip is not None and self._state is not RunnerState.FAULT:
            self._trip(trip)
        vented = self._state in VENTED_STATES and not (
            self._state is RunnerState.IDLE and self._manual is not None
        )
        if vented:
            self._cmd = np.zeros(N)
            outputs = np.zeros(N)
            self._hold_vented()
        else:
            try:
                self.rig.write_setpoints(outputs)
            except (LinkLost, OSError) as exc:
                self._link_errors += 1
                self._trip(Trip(f"link lost: {exc}"))
            except HalError as exc:
                self._link_errors += 1
                self._trip(Trip(f"setpoint write refused: {exc}"))
        if running and self._trigger_every and self._cycle % self._trigger_every == 0:
            trigger = getattr(self.rig, "trigger", None)
            if trigger is not None:
                try:
                    trigger.pulse()
                except (HalError, OSError) as exc:
                    self._log_limited("trigger", f"trigger pulse failed: {exc}")
        # 7. record
        self.history.append(now, self._cmd.copy(), measured.copy())
        if self._recorder is not None and (running or self._state in FINISHED_STATES):
            self._recorder.sample(
                self._cycle, t_s, self._state, self._cmd.copy(), measured.copy(), outputs.copy()
            )
        if self._loop_cycles % self.sample_every == 0:
            self.bus.publish(ev.Sample(t_s, self._cycle, self._cmd.copy(), measured.copy(), outputs.copy()))
        if now - self._last_stats_ns >= 1_000_000_000:
            self._last_stats_ns = now
            self.bus.publish(ev.Stats(t_s, self.stats()))
        if running:
            self._cycle += 1
        # a finished trial's recording closes after its last cycle is recorded
        if self._recorder is not None and self._state in FINISHED_STATES and self._finisher is None:
            self._start_finisher()

    # -- the program ---------------------------------------------------------------------------------
    def _advance(self, t_s: float, p: np.ndarray | None) -> None:
        """Run the current action(s) at ``t_s``; zero-time actions complete in the same cycle."""
        for _ in range(1000):  # bound the zero-time actions one cycle may run
            if self._action_i >= len(self._program):
                self._vent()
                self._set_state(RunnerState.DONE, "trial complete")
                self._end_trial()
                return
            action = self._program[self._action_i]
            if not self._action_started:
                self._start_action(action, t_s)
            done = self._step_action(action, t_s - self._action_t0, p)
            if not done:
                return
            if self._state is not RunnerState.RUNNING:
                return
            self._action_i += 1
            self._action_started = False
            if self._pause_requested:
                self._pause_requested = False
                self._set_state(RunnerState.PAUSED, "paused at step boundary")
                return

    def _start_action(self, action: Action, t_s: float) -> None:
        self._action_started = True
        self._action_t0 = t_s
        self._action_start = self._target.copy()
        target = self._target.copy()
        for name, kpa in action.step.pressures_kpa.items():
            target[CHANNELS.index(name)] = kpa
        self._action_target = target
        self._publish_event(ev.StepStarted(t_s, action.index, action.kind, action.describe()))
        if self._recorder is not None:
            self._recorder.event(t_s, "step", f"{action.step.label}:{action.kind}", action.describe())
        if action.kind == "mark":
            self._publish_event(ev.Mark(t_s, action.step.name))
            if self._recorder is not None:
                self._recorder.event(t_s, "mark", action.step.name, f"step {action.step.label}")

    def _step_action(self, action: Action, elapsed: float, p: np.ndarray | None) -> bool:
        kind = action.kind
        if kind in ("set", "ramp"):
            if action.duration_s <= 0:
                self._target = self._action_target.copy()
                return True
            f = min(max(elapsed / action.duration_s, 0.0), 1.0)
            self._target = self._action_start + (self._action_target - self._action_start) * f
            return elapsed >= action.duration_s
        if kind == "hold":
            return elapsed >= action.duration_s
        if kind == "mark":
            return True
        if kind == "wait":
            cond = action.step.condition
            assert cond is not None
            if cond.holds(self._signal(cond.signal, p)):
                self._log("info", f"step {action.step.label}: {cond} after {elapsed:.2f} s")
                return True
            if elapsed >= action.step.timeout_s:
                if action.step.on_timeout == "continue":
                    self._log(
                        "info", f"step {action.step.label}: {cond} not met in {action.step.timeout_s:g} s"
                    )
                    return True
                self._trip(
                    Trip(f"step {action.step.label}: {cond} not met within {action.step.timeout_s:g} s")
                )
                return False
            return False
        return True

    def _signal(self, name: str, p: np.ndarray | None) -> float:
        if name.endswith("_pressure_kpa"):
            if p is None:
                return math.nan
            return float(p[CHANNELS.index(name.split("_", 1)[0])])
        return self._angles.get(name, math.nan)

    # -- trial begin / end ----------------------------------------------------------------------------
    def _begin_trial(self, trial: Trial, recorder: Recorder | None, run_dir: Path | None) -> None:
        from hal.errors import HalError

        self._t0_ns = self._clock_now()
        self._cycle = 0
        self._lateness_ns = []
        self._late = 0
        self._overruns = 0
        self._faults = []
        self._angles = {}
        self._action_i = 0
        self._action_started = False
        self._pause_requested = False
        self._target = np.zeros(N)
        self._cmd = np.zeros(N)
        self._controller = ChannelController(trial.control, self.config.p_min_kpa, self.config.p_max_kpa)
        self._recorder = recorder
        self.run_dir = run_dir
        self.summary = None
        self._finisher = None
        self._finished.clear()
        self._trigger_every = (
            max(1, round(self.rate_hz / self.trigger_fps)) if self.trigger_fps and self.config.trigger else 0
        )
        try:
            status = self.rig.read_status()
            if status.watchdog_tripped:
                self.rig.clear_trip()
                self._log("info", "cleared a latched device-watchdog trip before starting")
        except (HalError, OSError):
            pass  # rigs without a status register
        self._release_vent()
        try:
            self.rig.set_pump(True)
        except (HalError, OSError) as exc:
            self._log("info", f"pump not switched on: {exc}")
        if self._online is not None and recorder is not None:
            self._online.activate(recorder, self._t0_ns)
        self._set_state(RunnerState.RUNNING, f"started {trial.name}")

    def _end_trial(self) -> None:
        """Called in the loop when a trial reaches DONE/ABORTED/FAULT; the finisher closes the folder."""
        self._manual = None
        if self._recorder is None:
            self._finished.set()

    def _start_finisher(self) -> None:
        recorder = self._recorder
        online = self._online
        state = self._state
        stats = self.stats()
        t_end = (self.clock() - self._t0_ns) / 1e9

        def finish() -> None:
            try:
                extra: dict[str, Any] = {
                    "final_state": state.value,
                    "fault_reason": self.fault_reason,
                    "duration_s": t_end,
                    "rate_hz": self.rate_hz,
                    "loop": {
                        k: stats[k]
                        for k in ("cycles", "late_cycles", "overruns", "within_1ms", "lateness_p99_ms")
                    },
                    "link": stats["link"],
                }
                if online is not None:
                    online.deactivate()
                    s = online.stats
                    lat = np.array(s.latencies_ms) if s.latencies_ms else np.zeros(0)
                    extra["camera"] = {
                        "frames": s.frames,
                        "reconstructed": s.reconstructed,
                        "dropped_frames": s.dropped,
                        "attempted": s.frames - s.dropped,
                        "success_rate": s.reconstructed / (s.frames - s.dropped)
                        if s.frames > s.dropped
                        else None,
                        "stalls": s.stalls,
                        "errors": s.errors[:5],
                        "fps": s.frames / t_end if t_end > 0 else None,
                        "latency_ms": {
                            "median": float(np.median(lat)) if lat.size else None,
                            "p95": float(np.percentile(lat, 95)) if lat.size else None,
                        },
                    }
                    if self.truth is not None:
                        try:
                            extra["ground_truth"] = self.truth(list(online.outcomes))
                        except Exception as exc:  # ground truth is a bonus; never lose the run for it
                            extra["ground_truth"] = {"error": str(exc)}
                else:
                    extra["camera"] = None
                assert recorder is not None
                recorder.close(extra)
                self.summary = json_summary(recorder.run_dir)
            finally:
                self._finished.set()

        self._finisher = threading.Thread(target=finish, name="controller-finish", daemon=True)
        self._finisher.start()
        self._recorder = None

    # -- faults and venting --------------------------------------------------------------------------
    def _trip(self, trip: Trip) -> None:
        """Vent in this cycle, latch FAULT."""
        self._vent()
        self._enter_fault(trip)

    def _enter_fault(self, trip: Trip) -> None:
        was_running = self._state in (RunnerState.RUNNING, RunnerState.PAUSED, RunnerState.ARMED)
        if self._state is RunnerState.FAULT:
            return
        self.fault_reason = trip.reason
        # the moment it was detected (and the vent sent), not the start of the cycle that saw it: a read
        # that waited out the link's timeout shows its wait here
        t_s = self._now_s(real=True)
        self._faults.append({"time_s": t_s, "reason": trip.reason, "channel": trip.channel})
        self.bus.publish(ev.Fault(t_s, trip.reason, trip.channel))
        if self._recorder is not None:
            self._recorder.event(t_s, "fault", trip.channel or "runner", trip.reason)
        self._set_state(RunnerState.FAULT, trip.reason)
        self._manual = None
        if was_running:
            self._end_trial()

    def _vent(self) -> None:
        from hal.errors import HalError

        try:
            self.rig.vent(True)
            self._vent_ok = True
        except (HalError, OSError) as exc:
            self._vent_ok = False
            self._log_limited("vent", f"vent command failed ({exc}); the device watchdog vents the rig")

    def _vent_direct(self) -> None:
        try:
            self.rig.vent(True)
            self._vent_ok = True
        except Exception:
            self._vent_ok = False

    def _release_vent(self) -> None:
        from hal.errors import HalError

        try:
            self.rig.vent(False)
            self._vent_ok = False
        except (HalError, OSError) as exc:
            raise ControllerError(f"cannot release the vent: {exc}") from exc

    def _hold_vented(self) -> None:
        """In a vented state: vent until confirmed, then feed the device watchdog."""
        from hal.errors import HalError

        if not self._vent_ok:
            self._vent()
            return
        try:
            self.rig.feed_watchdog()
        except (HalError, OSError):
            self._vent_ok = False

    def _loop_stalled(self, seconds: float) -> None:
        self._vent_direct()
        reason = f"control loop stalled for {seconds * 1e3:.0f} ms (loop watchdog); vented"
        # the loop may be stuck holding the lock; publish without it
        self.bus.publish(ev.Fault(self._now_s(), reason, None))
        self._commands.append((lambda: self._trip(Trip(reason)), Future()))

    # -- helpers -------------------------------------------------------------------------------------
    def _clock_now(self) -> int:
        # inside a cycle, everything that cycle does carries the cycle's time
        if threading.current_thread() is self._thread:
            return self._cycle_now
        return self.clock()

    def _now_s(self, real: bool = False) -> float:
        now = self.clock() if real else self._clock_now()
        if self._state in (RunnerState.RUNNING, RunnerState.PAUSED) or self._recorder is not None:
            return (now - self._t0_ns) / 1e9
        return (now - self._loop_t0_ns) / 1e9

    def _set_state(self, state: RunnerState, reason: str = "") -> None:
        previous = self._state
        if state is previous:
            return
        self._state = state
        t_s = self._now_s()
        self.bus.publish(ev.StateChanged(t_s, state, previous, reason))
        if self._recorder is not None:
            self._recorder.event(t_s, "state", state.value, reason)

    def _publish_event(self, event: ev.Event) -> None:
        self.bus.publish(event)

    def _log(self, level: str, message: str) -> None:
        t_s = self._now_s()
        self.bus.publish(ev.Log(t_s, level, message))
        if self._recorder is not None and level in ("info", "warning"):
            self._recorder.event(t_s, "info", "log", message)

    def _log_limited(self, key: str, message: str, every_s: float = 1.0) -> None:
        """Log a repeating problem (a failing read every cycle) at most once per ``every_s``."""
        now = self._clock_now()
        last = self._log_times.get(key)
        if last is None or now - last >= every_s * 1e9:
            self._log_times[key] = now
            self._log("info", message)

    def _frame_done(self, record: FrameRecord) -> None:
        """From the reconstruction worker: keep the angles for wait conditions, publish the result."""
        for i, f in enumerate(FINGERS):
            if math.isfinite(record.theta_deg[i]):
                self._angles[f"{f}_theta_deg"] = float(record.theta_deg[i])
                self._angles[f"{f}_phi_deg"] = float(record.phi_deg[i])
        for j, pname in enumerate(PALM):
            if math.isfinite(record.palm_deg[j]):
                self._angles[f"{pname}_phi_deg"] = float(record.palm_deg[j])
        self.bus.publish(
            ev.FrameResult(
                record.time_s,
                record.frame,
                record.ok,
                record.theta_deg.copy(),
                record.failure,
                record.latency_ms,
            )
        )


def json_summary(run_dir: Path) -> dict[str, Any]:
    import json

    return json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))


__all__ = ["RunnerState", "TrialError", "TrialRunner"]
