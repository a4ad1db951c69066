"""The trial runner: the thread-safe front of the controller, its command queue and the schedule of the
control loop; the only place that waits or sleeps.

States: IDLE → (load) ARMED → (start) RUNNING ⇄ PAUSED → DONE | ABORTED | FAULT. One loop thread, at
``rate_hz`` on an absolute schedule (``time.monotonic_ns``), runs the queued commands (start, pause,
abort, e-stop, ... from any thread), then one control cycle of the state machine
(:class:`controller.machine.StateMachine`): read and check the pressures, advance the program, shape,
control and write (or keep the rig vented), record. The pieces: :mod:`controller.cycle` (rig I/O and
interlocks), :mod:`controller.player` (the program), :mod:`controller.summary` (``summary.json``),
:mod:`controller.rundir` (run folders), :mod:`controller.online` (the camera, beside the loop, never
blocking it).

A trip vents every channel in the cycle that saw it and latches FAULT until :meth:`TrialRunner.clear_fault`.
Every way out of a trial — done, abort, fault, an exception in the loop, :meth:`close` — ends vented.
"""

from __future__ import annotations

import collections
import contextlib
import math
import sys
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller import events as ev
from controller.angle import AngleController, AngleSettings
from controller.cycle import ControlCycle, Notice
from controller.devices import Camera, Reconstructor
from controller.errors import ControllerError, TrialError
from controller.events import EventBus, RunnerState
from controller.machine import (
    ACTIVE_STATES,
    FINISHED_STATES,
    MachineSettings,
    StateMachine,
    channel_controller,
)
from controller.program import Action, compile_program
from controller.rundir import open_run
from controller.safety import LoopWatchdog, SafetyMonitor, Trip
from controller.sync import SampleHistory
from controller.trial import Trial
from hal.config import RigConfig
from hal.roles import Rig
from kinematics.names import CHANNELS, FINGERS, PALM
from vision.frame_record import FrameRecord

if TYPE_CHECKING:  # annotations only: vision.calib is not needed to run without a camera
    from controller.online import OnlineReconstruction
    from vision.calib import Calibration


class TrialRunner:
    """Runs trials on a connected rig. See ``docs/controller.md`` (and the module docstring).

    ``rig``: a :class:`hal.roles.Rig`; ``rig_config``: its :class:`hal.RigConfig`. ``camera``: a
    :class:`controller.devices.Camera` (or None); ``reconstructor``: a
    :class:`controller.devices.Reconstructor` (None: frames are recorded without reconstruction).
    ``out_dir``: where run folders are made (None: no recording). ``trigger_fps``: pulse the rig's trigger
    output at this rate while a trial runs. ``truth``: a callable ``(outcomes) -> dict`` giving
    ground-truth figures for the summary (simulator). ``program``: ``trial`` compiled (see :meth:`load`).
    ``live_url``: a live rerun viewer's gRPC address (:class:`vision.rerun_viewer.LiveViewer`).
    ``laws``: each channel's pressure → angle law (:class:`actuation.PressureAngleLaw`, by channel name)
    for angle control; None: :func:`actuation.nominal_laws`. ``angle_settings``: the angle controller's
    tuning (:class:`controller.angle.AngleSettings`; its pose times are the rig's). ``laws_note``: a
    warning logged at the start of every trial with angle steps (e.g. "on the nominal laws").
    """

    def __init__(
        self,
        rig: Rig,
        rig_config: RigConfig,
        trial: Trial | None = None,
        *,
        program: list[Action] | None = None,
        rate_hz: float | None = None,
        camera: Camera | None = None,
        reconstructor: Reconstructor | None = None,
        calib: Calibration | None = None,
        out_dir: str | Path | None = "runs",
        clock: Callable[[], int] = time.monotonic_ns,
        sample_event_hz: float = 20.0,
        margin_kpa: float = 5.0,
        loop_watchdog_s: float | None = None,
        trigger_fps: float | None = None,
        truth: Callable[[list[FrameRecord]], dict[str, Any]] | None = None,
        image_every: int = 1,
        frame_queue: int = 1,
        flush_interval_s: float = 0.2,
        bus: EventBus | None = None,
        history: SampleHistory | None = None,
        hand_off: Callable[[RunnerState, str | None, float, dict[str, Any]], None] | None = None,
        live_url: str | None = None,
        laws: dict[str, Any] | None = None,
        angle_settings: AngleSettings | None = None,
        laws_note: str | None = None,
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
        self.calib = calib if calib is not None or reconstructor is None else reconstructor.calib
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.image_every = image_every
        self.frame_queue = frame_queue
        self.flush_interval_s = flush_interval_s
        self.live_url = live_url  # each trial's recording also streams to this live viewer
        self.safety = SafetyMonitor(rig_config, margin_kpa=margin_kpa)
        self.bus = bus if bus is not None else EventBus()
        self.history = history if history is not None else SampleHistory(max(256, int(self.rate_hz * 4)))
        settings = MachineSettings(
            self.rate_hz,
            max(1, round(self.rate_hz / sample_event_hz)),
            trigger_fps,
            truth,
            hand_off,
            laws_note,
        )
        self._io = ControlCycle(rig, self.safety, channel_controller(rig_config))
        self.angle = angle_controller(rig_config, laws, angle_settings)
        self._machine = StateMachine(
            rig_config, self._io, self.bus, self.history, settings, clock, self._in_loop, self.angle
        )
        self.loop_watchdog_s = float(loop_watchdog_s or rig_config.loop_watchdog_s)
        self._watchdog = LoopWatchdog(self.loop_watchdog_s, self._loop_stalled)
        self._stall_lock = threading.Lock()
        self._stall_announced = False  # the watchdog announced a stall; the loop latches it next cycle
        self._lock = threading.RLock()
        self._commands: collections.deque[tuple[Callable[[], Any], Future]] = collections.deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._online: OnlineReconstruction | None = None
        self._ticker = threading.Event()  # never set: a wait with a timeout
        self.scheduling = "normal scheduling (in the caller's process)"  # the loop's process: hal.realtime
        if trial is not None:
            self.load(trial, program)

    # -- public API: state and observers --------------------------------------------------------
    @property
    def state(self) -> RunnerState:
        return self._machine.state

    @property
    def fault_reason(self) -> str | None:
        """Why the runner is in FAULT (None once cleared)."""
        return self._machine.fault_reason

    @property
    def t0_ns(self) -> int:
        """``time.monotonic_ns()`` at the current (or last) trial's start: ``time_s`` zero."""
        return self._machine.t0_ns

    @property
    def trial(self) -> Trial | None:
        return self._machine.trial

    @property
    def run_dir(self) -> Path | None:
        """The current (or last) trial's run folder; None without ``out_dir``."""
        return self._machine.run_dir

    @property
    def summary(self) -> dict[str, Any] | None:
        """The last trial's ``summary.json``, once its run folder is written."""
        return self._machine.summary

    def subscribe(self, maxsize: int = 1000):
        return self.bus.subscribe(maxsize)

    def unsubscribe(self, q) -> None:
        self.bus.unsubscribe(q)

    def stats(self) -> dict[str, Any]:
        m = self._machine
        online = self._online.stats if self._online is not None else None
        try:
            link = self.rig.link_stats()
        except Exception as exc:  # a stats call must never raise into an observer
            link = {"error": str(exc)}
        return {
            "rate_hz": self.rate_hz,
            "cycle_rate_hz": m.timing.cycle_rate_hz(),
            "cycles": m.cycle_index,
            "loop_cycles": m.loop_cycles,
            **m.timing.lateness_stats(),
            "own_process": False,
            "scheduling": self.scheduling,
            "link": link,
            "link_errors": self._io.link_errors,
            "frames": online.frames if online else 0,
            "reconstructed": online.reconstructed if online else 0,
            "dropped_frames": online.dropped if online else 0,
            "fps": self._fps(),
            "events_dropped": self.bus.dropped,
        }

    def _fps(self) -> float:
        if self._online is None or self.state not in ACTIVE_STATES:
            return 0.0
        t = (self.clock() - self.t0_ns) / 1e9
        return self._online.stats.frames / t if t > 0 else 0.0

    # -- public API: commands (any thread) -------------------------------------------------------
    def start_loop(self) -> None:
        """Start the control loop (IDLE, vented, reading pressures). Idempotent."""
        if self._closed:
            raise ControllerError("the runner is closed; make a new one")
        if self._thread is not None:
            return
        self._machine.loop_t0_ns = self.clock()
        self._thread = threading.Thread(target=self._loop, name="controller-loop", daemon=True)
        self._thread.start()
        self._watchdog.start()
        if self.camera is not None:
            # the camera and recorder threads hold the GIL in short bursts; a short switch interval lets
            # the loop thread take it within ~0.5 ms of waking instead of the default 5 ms
            sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))
            from controller.online import OnlineReconstruction  # lazy: only with a camera (OpenCV)

            self._online = OnlineReconstruction(
                self.camera, self.reconstructor, self.history, self._frame_done, self.calib, self.frame_queue
            )
            self._machine.online = self._online
            self._online.start()

    def load(self, trial: Trial, program: list[Action] | None = None) -> None:
        """IDLE/DONE/ABORTED → ARMED. Without ``program`` the trial is validated against the rig and
        compiled here (raises :class:`TrialError`); with it, the caller has done both, once
        (``load_trial(path, rig_config)``, then :func:`controller.program.compile_program`)."""
        if program is None:
            trial.validate(self.config, {lp.name: lp.law for lp in self.angle.loops})
            program = compile_program(trial)
        trial.check_waits(online=self.camera is not None and self.reconstructor is not None)
        self._machine.finished.wait(30.0)  # the previous run folder is closing; let it finish first
        self._run_command(lambda: self._machine.load(trial, program))

    def start(self) -> Path | None:
        """ARMED → RUNNING. Opens the run folder; returns it (None without ``out_dir``)."""
        if self._thread is None:
            self.start_loop()
        trial = self.trial
        if self.state is not RunnerState.ARMED or trial is None:
            raise ControllerError(f"cannot start in state {self.state.value}; load a trial first")
        run_dir, recorder = open_run(self, trial)
        try:
            self._run_command(lambda: self._machine.begin(recorder, run_dir))
        except BaseException:
            if recorder is not None:
                recorder.close({"final_state": "not started"})
            raise
        return run_dir

    def pause(self) -> None:
        """RUNNING → PAUSED at the next step boundary (setpoints held)."""
        self._run_command(self._machine.request_pause)

    def resume(self) -> None:
        self._run_command(self._machine.resume)

    def abort(self, reason: str = "aborted by operator") -> None:
        """→ ABORTED and vent (from any running state)."""
        self._run_command(lambda: self._machine.abort(reason))

    def estop(self, reason: str = "operator e-stop") -> None:
        """Vent now (within one cycle) and latch FAULT with ``reason``."""
        if self._thread is None or not self._thread.is_alive():
            self._io.vent_direct()
            with self._lock:
                self._machine.enter_fault(Trip(reason))
            return
        self._run_command(lambda: self._machine.trip(Trip(reason)))

    def clear_fault(self) -> bool:
        """FAULT → IDLE if the cause is gone (link up, pressures back within limits); returns whether it did."""
        self._machine.finished.wait(30.0)
        return bool(self._run_command(self._machine.clear_fault))

    def set_manual(self, channel: str, kpa: float) -> None:
        """IDLE only: hold ``channel`` at ``kpa`` (ValueError beyond its limits or for an unknown channel)."""
        if channel not in CHANNELS:
            raise ValueError(f"unknown channel {channel!r}; channels are {', '.join(CHANNELS)}")
        i = CHANNELS.index(channel)
        lo, hi = self.safety.p_min[i], self.safety.p_max[i]
        if not (math.isfinite(kpa) and lo <= kpa <= hi):
            raise ValueError(f"{channel} = {kpa} kPa is outside its limits [{lo:g}, {hi:g}] kPa")
        self._run_command(lambda: self._machine.set_manual(i, kpa))

    def set_manual_angle(self, finger: str, deg: float | None) -> None:
        """IDLE only: hold ``finger`` at ``deg`` degrees under angle control (None: release it to the
        pressure it holds). ValueError outside its reachable range or for an unknown finger."""
        k, value = check_manual_angle(self.config, self.angle, finger, deg)
        self._run_command(lambda: self._machine.set_manual_angle(k, value))

    def wait(self, timeout_s: float | None = None, states: tuple[RunnerState, ...] = FINISHED_STATES) -> bool:
        """Block the caller until the runner is in one of ``states`` and the run folder is written."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        finished = self._machine.finished
        while not (self.state in states and (self.state not in FINISHED_STATES or finished.is_set())):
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
                self._run_command(self._machine.close, timeout_s=2.0)
        self._closed = True
        self._stop.set()
        if self._thread is not None and threading.current_thread() is not self._thread:
            self._thread.join(5.0)
        self._watchdog.stop()
        self._io.vent_direct()
        if self._machine.finisher is not None:
            self._machine.finisher.join(60.0)
        if self._online is not None:
            self._online.stop()

    # -- commands plumbing --------------------------------------------------------------------------
    def _run_command(self, fn: Callable[[], Any], timeout_s: float = 5.0) -> Any:
        alive = self._thread is not None and self._thread.is_alive()
        if not alive or self._in_loop():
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

    def _in_loop(self) -> bool:
        return threading.current_thread() is self._thread

    # -- the loop -------------------------------------------------------------------------------------
    def _loop(self) -> None:
        m = self._machine
        period_ns = int(1e9 / self.rate_hz)
        next_ns = self.clock()
        previous: int | None = None
        try:
            m.vent()
            while not self._stop.is_set():
                now = self.clock()
                if now < next_ns:
                    # the one sleep of the controller: until this cycle's scheduled start
                    self._stop.wait((next_ns - now) / 1e9)
                    now = self.clock()
                m.timing.started(now, now - next_ns, m.state in ACTIVE_STATES)
                # the real interval, so slew limits and the PID's integral follow the clock after a late
                # cycle; capped so one stall cannot allow a large step
                dt = min(now - previous, 2 * period_ns) / 1e9 if previous is not None else period_ns / 1e9
                previous_start, previous = previous, now
                with self._lock:
                    m.cycle_started(now)
                    self._drain_commands()
                    self._check_gap(now, previous_start)
                    m.cycle(now, dt, self.stats)
                self._watchdog.kick()
                next_ns += period_ns
                after = self.clock()
                if after - next_ns > period_ns:  # fell more than a cycle behind: skip, do not burst
                    missed = (after - next_ns) // period_ns
                    m.timing.overruns += int(missed)
                    next_ns += missed * period_ns
        except Exception as exc:  # the loop must never die leaving pressure in the hand
            self._io.vent_direct()
            with self._lock:
                m.enter_fault(Trip(f"control loop crashed: {type(exc).__name__}: {exc}"))
                m.log("error", "".join(traceback.format_exception(exc)))
                if m.recorder is not None and m.finisher is None:
                    m.start_finisher(self.stats())
        finally:
            self._io.vent_direct()

    def _check_gap(self, now: int, previous: int | None) -> None:
        """In the loop: a gap since the previous cycle longer than the loop watchdog (the whole process
        was stopped or starved, so the watchdog's thread may not have run either) is handled like the
        watchdog's call, in the loop."""
        gap_s = (now - previous) / 1e9 if previous is not None else 0.0
        if gap_s > self.loop_watchdog_s:
            self._stalled(gap_s, in_loop=True)

    def _loop_stalled(self, seconds: float) -> None:
        """From the watchdog's thread: the loop has not cycled for ``seconds``."""
        self._io.vent_direct()
        self._stalled(seconds, in_loop=False)

    def _stalled(self, seconds: float, in_loop: bool) -> None:
        """A stall of the loop. While the rig holds pressure: FAULT (vented), announced once; while it is
        vented anyway (nothing commanded, the device watchdog fed again at the next cycle): one log line.
        A fault already latched: nothing more (one event and one log line per fault)."""
        m = self._machine
        reason = stall_reason(seconds)
        # the watchdog's thread and the loop (after its whole process was stopped) may both see one stall
        with self._stall_lock:
            if m.state is RunnerState.FAULT or self._stall_announced:
                return
            if not m.pressurised():
                if in_loop:
                    said = f"control loop stalled for {seconds * 1e3:.0f} ms (loop watchdog) while vented; no fault"
                    m.notify([Notice("stall", said)], 10.0)
                return
            if in_loop:
                m.trip(Trip(reason))
                return
            # the loop may be stuck holding the runner's lock; publish without it, latch when it runs again
            self._stall_announced = True
            self.bus.publish(ev.Fault(m.now_s(), reason, None))

        def latch() -> None:
            m.trip(Trip(reason), announced=True)
            self._stall_announced = False

        self._commands.append((latch, Future()))

    def _frame_done(self, record: FrameRecord) -> None:
        """From the reconstruction worker: keep the angles for wait conditions, publish the result."""
        capture_ns = self._machine.t0_ns + int(record.capture_s * 1e9)
        self.angle.offer(record.theta_deg, capture_ns, time.monotonic_ns(), record.capture_exact)
        angles = self._machine.angles
        for i, f in enumerate(FINGERS):
            if math.isfinite(record.theta_deg[i]):
                angles[f"{f}_theta_deg"] = float(record.theta_deg[i])
                angles[f"{f}_phi_deg"] = float(record.phi_deg[i])
        for j, pname in enumerate(PALM):
            if math.isfinite(record.palm_deg[j]):
                angles[f"{pname}_phi_deg"] = float(record.palm_deg[j])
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


def angle_controller(
    rig_config: RigConfig, laws: dict[str, Any] | None, settings: AngleSettings | None = None
) -> AngleController:
    """The angle controller of a runner on ``rig_config`` with ``laws`` (None: the nominal laws) and
    ``settings`` (None: the defaults), the vision-loss times taken from the rig."""
    from dataclasses import replace

    from actuation import nominal_laws

    settings = replace(
        settings or AngleSettings(), pose_hold_s=rig_config.pose_hold_s, pose_fault_s=rig_config.pose_fault_s
    )
    p_min, p_max = rig_config.limit_arrays
    return AngleController(laws or nominal_laws(), p_min, p_max, settings)


def check_manual_angle(
    rig_config: RigConfig, angle: AngleController | None, finger: str, deg: float | None
) -> tuple[int, float]:
    """``finger``'s index and ``deg`` (NaN for None) once checked against its reachable range."""
    from controller.trial import reachable_deg

    if finger not in FINGERS:
        raise ValueError(f"unknown finger {finger!r}; angle control is for {', '.join(FINGERS)}")
    k = FINGERS.index(finger)
    if deg is None:
        return k, math.nan
    laws = {lp.name: lp.law for lp in angle.loops} if angle is not None else None
    lo, hi, why = reachable_deg(finger, rig_config, laws)
    if not (math.isfinite(deg) and lo <= deg <= hi):
        raise ValueError(f"{finger} = {deg}° is outside its reachable range [{lo:.1f}, {hi:.1f}]° ({why})")
    return k, float(deg)


def stall_reason(seconds: float) -> str:
    return f"control loop stalled for {seconds * 1e3:.0f} ms (loop watchdog); vented"


__all__ = ["RunnerState", "TrialError", "TrialRunner", "stall_reason"]
