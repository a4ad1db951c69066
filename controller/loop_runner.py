"""The trial runner with its control loop in a process of its own (:mod:`controller.loop_proc`), so the camera,
the recorder, the online reconstruction and the UI in this process never take the loop's time.

:class:`ProcessRunner` has the public API of :class:`controller.runner.TrialRunner` (state, fault_reason,
t0_ns, trial, run_dir, summary, subscribe/unsubscribe, stats, start_loop, load, start, pause, resume,
abort, estop, clear_fault, set_manual, wait, close); it opens the rig in the loop's process from the rig
config instead of taking an open rig. Here: the run folder and its recorder, the camera and the online
reconstruction, the event bus. From the loop: every event, every cycle's sample (recorded, and kept for
pairing frames with pressures), the moment a trial ends. To the loop: the commands and the latest
reconstructed angles (for ``wait until`` conditions) and the poses with their capture times (for the angle
controller, which runs in the loop's process beside the program: docs/controller.md, "Angle control").

If the loop's process dies, this side latches FAULT (the device watchdog vents the rig: nobody feeds it)
and finishes the run folder; if this process dies, the loop's process vents, closes the rig and exits.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller import events as ev
from controller.errors import ControllerError
from controller.events import EventBus, RunnerState
from controller.finish import finish_run
from controller.loop_link import LoopLink
from controller.machine import ACTIVE_STATES, FINISHED_STATES
from controller.program import Action, compile_program
from controller.recorder import Recorder
from controller.rundir import open_run
from controller.safety import SafetyMonitor
from controller.sync import SampleHistory
from controller.trial import Trial
from hal.config import RigConfig
from kinematics.names import CHANNELS, FINGERS, PALM
from vision.frame_record import FrameRecord

if TYPE_CHECKING:  # annotations only: a run without a camera needs neither
    from controller.devices import Camera, Reconstructor
    from controller.online import OnlineReconstruction
    from vision.calib import Calibration


class ProcessRunner:
    """Runs trials with the control loop in its own process. See ``docs/controller.md``.

    ``rig_config``: the :class:`hal.RigConfig` of the rig, which the loop's process opens (and closes).
    ``start_timeout_s``: how long the loop's process may take to start, open the rig and cycle. The other
    arguments are :class:`controller.runner.TrialRunner`'s; ``loop_watchdog_s`` defaults to the rig's
    ``[rig] loop_watchdog_s``.
    """

    def __init__(
        self,
        rig_config: RigConfig,
        trial: Trial | None = None,
        *,
        program: list[Action] | None = None,
        rate_hz: float | None = None,
        camera: Camera | None = None,
        reconstructor: Reconstructor | None = None,
        calib: Calibration | None = None,
        out_dir: str | Path | None = "runs",
        sample_event_hz: float = 20.0,
        margin_kpa: float = 5.0,
        loop_watchdog_s: float | None = None,
        trigger_fps: float | None = None,
        truth: Any = None,
        image_every: int = 1,
        frame_queue: int = 1,
        flush_interval_s: float = 0.2,
        start_timeout_s: float = 60.0,
        live_url: str | None = None,
        laws: dict[str, Any] | None = None,
        angle_settings: Any = None,
        laws_note: str | None = None,
    ) -> None:
        self.config = rig_config
        self.laws = laws  # the loop's process runs the angle controller on them (None: nominal)
        rate = rate_hz or (trial.rate_hz if trial else None) or rig_config.control_rate_hz or 100.0
        if not 1.0 <= rate <= 2000.0:
            raise ControllerError(f"control rate {rate:g} Hz is outside 1..2000 Hz")
        self.rate_hz = float(rate)
        self.loop_watchdog_s = float(loop_watchdog_s or rig_config.loop_watchdog_s)
        self.options = {
            "rate_hz": self.rate_hz,
            "sample_event_hz": sample_event_hz,
            "margin_kpa": margin_kpa,
            "loop_watchdog_s": self.loop_watchdog_s,
            "trigger_fps": trigger_fps,
            "laws": laws,
            "angle_settings": angle_settings,
            "laws_note": laws_note,
        }
        self.camera = camera
        self.reconstructor = reconstructor
        self.calib = calib if calib is not None or reconstructor is None else reconstructor.calib
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.truth = truth
        self.image_every = image_every
        self.frame_queue = frame_queue
        self.flush_interval_s = flush_interval_s
        self.live_url = live_url  # each trial's recording also streams to this live viewer
        self.safety = SafetyMonitor(rig_config, margin_kpa=margin_kpa)  # the limits, for set_manual's errors
        self.bus = EventBus()
        self.history = SampleHistory(capacity=max(256, int(self.rate_hz * 4)))
        self.finished = threading.Event()  # set while no run folder is being written
        self.finished.set()
        self._state = RunnerState.IDLE
        self._fault_reason: str | None = None
        self._t0_ns = 0
        self._trial: Trial | None = None
        self._run_dir: Path | None = None
        self._summary: dict[str, Any] | None = None
        self._loop_stats: dict[str, Any] = {}
        self._recorder: Recorder | None = None
        self._online: OnlineReconstruction | None = None
        self._finisher: threading.Thread | None = None
        self._link = LoopLink(rig_config, self.options, self._dispatch, self._lost, start_timeout_s)
        self._started = False
        self._closed = False
        self._ticker = threading.Event()  # never set: a wait with a timeout
        if trial is not None:
            self.load(trial, program)

    # -- public API: state and observers --------------------------------------------------------
    @property
    def state(self) -> RunnerState:
        return self._state

    @property
    def fault_reason(self) -> str | None:
        """Why the runner is in FAULT (None once cleared)."""
        return self._fault_reason

    @property
    def t0_ns(self) -> int:
        """``time.monotonic_ns()`` at the current (or last) trial's start: ``time_s`` zero."""
        return self._t0_ns

    @property
    def trial(self) -> Trial | None:
        return self._trial

    @property
    def run_dir(self) -> Path | None:
        return self._run_dir

    @property
    def summary(self) -> dict[str, Any] | None:
        """The last trial's ``summary.json``, once its run folder is written."""
        return self._summary

    @property
    def loop_pid(self) -> int | None:
        """The process id of the control loop's process (None before :meth:`start_loop`)."""
        return self._link.pid

    def subscribe(self, maxsize: int = 1000):
        return self.bus.subscribe(maxsize)

    def unsubscribe(self, q) -> None:
        self.bus.unsubscribe(q)

    def stats(self) -> dict[str, Any]:
        """:meth:`controller.runner.TrialRunner.stats`: the loop's figures (asked of the loop's process;
        its last report when it cannot answer) with this side's camera and event figures."""
        loop = self._loop_stats
        if self._link.alive() and not self._link.on_receiver():
            with contextlib.suppress(Exception):
                loop = self._link.call("stats", timeout_s=1.0)
        return self._with_camera(loop)

    def _with_camera(self, loop: dict[str, Any]) -> dict[str, Any]:
        online = self._online.stats if self._online is not None else None
        fps = 0.0
        if online is not None and self._state in ACTIVE_STATES:
            t = (time.monotonic_ns() - self._t0_ns) / 1e9
            fps = online.frames / t if t > 0 else 0.0
        return {
            **loop,
            "own_process": True,
            "loop_pid": self.loop_pid,
            "frames": online.frames if online else 0,
            "reconstructed": online.reconstructed if online else 0,
            "dropped_frames": online.dropped if online else 0,
            "fps": fps,
            "events_dropped": self.bus.dropped,
        }

    # -- public API: commands (any thread) -------------------------------------------------------
    def start_loop(self) -> None:
        """Start the loop's process (it opens the rig, vents, cycles) and return once it cycles.
        Idempotent. Raises :class:`ControllerError` when it cannot start (the rig did not open)."""
        if self._closed:
            raise ControllerError("the runner is closed; make a new one")
        if self._started:
            return
        self._started = True
        try:
            self._loop_stats = self._link.start()
        except BaseException:
            self._closed = True
            raise
        if self.camera is not None:
            from controller.online import OnlineReconstruction  # lazy: only with a camera (OpenCV)

            self._online = OnlineReconstruction(
                self.camera, self.reconstructor, self.history, self._frame_done, self.calib, self.frame_queue
            )
            self._online.start()

    def load(self, trial: Trial, program: list[Action] | None = None) -> None:
        """IDLE/DONE/ABORTED → ARMED (see :meth:`controller.runner.TrialRunner.load`)."""
        if program is None:
            trial.validate(self.config, self.laws)
            program = compile_program(trial)
        trial.check_waits(online=self.camera is not None and self.reconstructor is not None)
        self.finished.wait(30.0)  # the previous run folder is closing; let it finish first
        self.start_loop()
        self._link.call("load", trial, program)
        self._trial = trial

    def start(self) -> Path | None:
        """ARMED → RUNNING. Opens the run folder; returns it (None without ``out_dir``)."""
        self.start_loop()
        trial = self._trial
        if self._state is not RunnerState.ARMED or trial is None:
            why = f" ({self._fault_reason})" if self._state is RunnerState.FAULT else ""
            raise ControllerError(f"cannot start in state {self._state.value}{why}; load a trial first")
        run_dir, recorder = open_run(self, trial)
        # recording before the loop starts the trial: its first rows may arrive before the reply
        self._recorder, self._run_dir, self._summary = recorder, run_dir, None
        self.finished.clear()
        try:
            self._t0_ns = self._link.call("begin", recorder is not None)
        except BaseException:
            self._recorder = None
            if recorder is not None:
                recorder.close({"final_state": "not started"})
            self.finished.set()
            raise
        if self._online is not None and recorder is not None:
            self._online.activate(recorder, self._t0_ns)
        if recorder is None:
            self.finished.set()
        return run_dir

    def pause(self) -> None:
        """RUNNING → PAUSED at the next step boundary (setpoints held)."""
        self._link.call("pause")

    def resume(self) -> None:
        self._link.call("resume")

    def abort(self, reason: str = "aborted by operator") -> None:
        """→ ABORTED and vent (from any running state)."""
        self._link.call("abort", reason)

    def estop(self, reason: str = "operator e-stop") -> None:
        """Vent now (within one cycle) and latch FAULT with ``reason``; without a live loop, latch FAULT
        here (nobody feeds the device watchdog, which vents the rig)."""
        if not self._link.alive():
            self._latch_fault(
                f"{reason} (the control loop's process is not running; the device watchdog vents)"
            )
            return
        self._link.call("estop", reason)

    def clear_fault(self) -> bool:
        """FAULT → IDLE if the cause is gone (link up, pressures back within limits); returns whether it did."""
        self.finished.wait(30.0)
        if not self._link.alive():
            return False
        return bool(self._link.call("clear_fault"))

    def set_manual(self, channel: str, kpa: float) -> None:
        """IDLE only: hold ``channel`` at ``kpa`` (ValueError beyond its limits or for an unknown channel)."""
        if channel not in CHANNELS:
            raise ValueError(f"unknown channel {channel!r}; channels are {', '.join(CHANNELS)}")
        i = CHANNELS.index(channel)
        lo, hi = self.safety.p_min[i], self.safety.p_max[i]
        if not (math.isfinite(kpa) and lo <= kpa <= hi):
            raise ValueError(f"{channel} = {kpa} kPa is outside its limits [{lo:g}, {hi:g}] kPa")
        self._link.call("set_manual", i, kpa)

    def set_manual_angle(self, finger: str, deg: float | None) -> None:
        """IDLE only: hold ``finger`` at ``deg`` degrees under angle control (None: release it);
        see :meth:`controller.runner.TrialRunner.set_manual_angle`."""
        from controller.runner import angle_controller, check_manual_angle

        k, value = check_manual_angle(self.config, angle_controller(self.config, self.laws), finger, deg)
        self._link.call("set_manual_angle", k, value)

    def wait(self, timeout_s: float | None = None, states: tuple[RunnerState, ...] = FINISHED_STATES) -> bool:
        """Block the caller until the runner is in one of ``states`` and the run folder is written."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not (self._state in states and (self._state not in FINISHED_STATES or self.finished.is_set())):
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self._ticker.wait(0.02)
        return True

    def close(self) -> None:
        """Stop the loop (it vents and closes the rig), finish the recording. Idempotent; from any thread."""
        if self._closed:
            return
        self._closed = True
        if self._link.alive():
            with contextlib.suppress(Exception):
                self._link.call("close", timeout_s=5.0)  # a trial still running ends ABORTED and is finished
        self._link.stop()
        if self._finisher is not None:
            self._finisher.join(60.0)
        if self._online is not None:
            self._online.stop()

    # -- what comes back from the loop ---------------------------------------------------------------
    def _dispatch(self, item: tuple) -> None:
        """One item from the loop (see :mod:`controller.loop_proc`), on the link's receiving thread."""
        kind = item[0]
        if kind == "h":
            self.history.append(item[1], item[2], item[3])
        elif kind == "ev":
            self._on_event(item[1])
        elif kind == "rs" and self._recorder is not None:
            cycle, t_s, state, sp, p, out = item[1:]
            self._recorder.sample(cycle, t_s, RunnerState(state), sp, p, out)
        elif kind == "re" and self._recorder is not None:
            self._recorder.event(*item[1:])
        elif kind == "snapshot":
            state, self._fault_reason, self._t0_ns = item[1]
            self._state = RunnerState(state)
        elif kind == "fin":
            self._finish(RunnerState(item[1]), item[2], item[3], item[4])

    def _on_event(self, e: ev.Event) -> None:
        if isinstance(e, ev.StateChanged):
            self._state = e.state
            if e.state is RunnerState.FAULT:
                self._fault_reason = e.reason
            elif e.previous is RunnerState.FAULT:
                self._fault_reason = None
        elif isinstance(e, ev.Stats):
            self._loop_stats = e.stats
            e = ev.Stats(e.t_s, self._with_camera(e.stats))
        self.bus.publish(e)

    def _finish(self, state: RunnerState, reason: str | None, t_end_s: float, stats: dict[str, Any]) -> None:
        """The loop ended a trial: close its run folder in a thread of its own."""
        recorder, self._recorder = self._recorder, None
        if recorder is None:
            self.finished.set()
            return
        figures_stats = self._with_camera(stats)

        def finish() -> None:
            try:
                self._summary = finish_run(
                    recorder,
                    self._online,
                    self.truth,
                    state=state,
                    fault_reason=reason,
                    t_end_s=t_end_s,
                    rate_hz=self.rate_hz,
                    stats=figures_stats,
                )
            finally:
                self.finished.set()

        self._finisher = threading.Thread(target=finish, name="controller-finish", daemon=True)
        self._finisher.start()

    def _lost(self, why: str) -> None:
        """The loop's process ended while not being stopped: FAULT, and the run folder is finished."""
        self._latch_fault(f"the control loop's process ended ({why}); the device watchdog vents the rig")

    def _latch_fault(self, reason: str) -> None:
        if self._state is RunnerState.FAULT:
            return
        previous = self._state
        t_s = (time.monotonic_ns() - self._t0_ns) / 1e9 if self._t0_ns else 0.0
        self._fault_reason = reason
        self._state = RunnerState.FAULT
        self.bus.publish(ev.Fault(t_s, reason, None))
        self.bus.publish(ev.StateChanged(t_s, RunnerState.FAULT, previous, reason))
        if self._recorder is not None:
            self._recorder.event(t_s, "fault", "runner", reason)
            self._recorder.event(t_s, "state", "fault", reason)
            stats = {**self._loop_stats, "cycles": self._loop_stats.get("cycles", 0)}
            self._finish(RunnerState.FAULT, reason, t_s, stats)

    def _frame_done(self, record: FrameRecord) -> None:
        """From the reconstruction worker: the angles to the loop (wait conditions), the result published."""
        angles: dict[str, float] = {}
        for i, f in enumerate(FINGERS):
            if math.isfinite(record.theta_deg[i]):
                angles[f"{f}_theta_deg"] = float(record.theta_deg[i])
                angles[f"{f}_phi_deg"] = float(record.phi_deg[i])
        for j, pname in enumerate(PALM):
            if math.isfinite(record.palm_deg[j]):
                angles[f"{pname}_phi_deg"] = float(record.palm_deg[j])
        if angles:
            self._link.send(("angles", angles))
        if record.ok or np.isfinite(record.theta_deg).any():
            capture_ns = self._t0_ns + int(record.capture_s * 1e9)
            exact = record.capture_exact
            self._link.send(("poses", record.theta_deg.copy(), capture_ns, time.monotonic_ns(), exact))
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
