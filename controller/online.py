"""Online reconstruction beside the control loop: camera frames → bounded queue → Reconstructor → recorder.

A reader thread takes frames from the camera (a :class:`hal.camera.FrameSource`, stamped on arrival with
``time.monotonic_ns``), pairs each with the pressures interpolated at its timestamp
(:class:`controller.sync.SampleHistory`) and puts it in a queue of ``queue_size`` frames. A worker thread
reconstructs from that queue. When the worker falls behind, the oldest queued frame is dropped: it is
counted and still written to frames.csv (pressures, ``failure = "dropped: ..."``), never silently lost.
The control loop never waits for any of this.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.recorder import FrameRecord
from controller.sync import SampleHistory
from kinematics.names import FINGERS, PALM

#: How long a frame that arrived after the latest control cycle waits for the next one before it is
#: paired with the latest (s): longer than a late cycle on a busy machine, short beside a lost link.
PAIR_WAIT_S = 0.2


@dataclass
class FrameOutcome:
    """What the comparison with ground truth needs of one frame: ``theta_deg``/``phi_deg`` (6,) NaN where
    not ok, ``palm_deg`` (3,), ``code`` the frame-index code read from the image (simulated camera)."""

    frame: int
    code: int | None
    ok: bool
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    palm_deg: np.ndarray
    latency_ms: float


@dataclass
class OnlineStats:
    frames: int = 0
    reconstructed: int = 0
    dropped: int = 0
    source_dropped: int = 0
    stalls: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class OnlineReconstruction:
    """Runs while the camera is open; frames are recorded only while :meth:`activate` is in effect.

    ``on_result(FrameRecord, FrameOutcome)`` is called from the worker thread for every reconstructed frame
    (the runner publishes the event and keeps the latest angles for wait conditions).
    """

    def __init__(
        self,
        camera: Any,
        reconstructor: Any,
        history: SampleHistory,
        on_result: Callable[[FrameRecord, FrameOutcome], None],
        calib: Any = None,
        queue_size: int = 1,
        read_timeout_s: float = 1.0,
    ) -> None:
        self.camera = camera
        self.reconstructor = reconstructor
        self.history = history
        self.on_result = on_result
        self.calib = calib if calib is not None else getattr(reconstructor, "calib", None)
        self.queue_size = max(1, queue_size)
        self.read_timeout_s = read_timeout_s
        self.stats = OnlineStats()
        self.outcomes: list[FrameOutcome] = []
        self._queue: collections.deque[FrameRecord] = collections.deque()
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._recorder: Any = None
        self._t0_ns = 0
        self._first_index: int | None = None
        self._threads: list[threading.Thread] = []
        self._idle = threading.Event()
        self._idle.set()
        self._active = threading.Event()

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        for target, name in ((self._read_loop, "camera-reader"), (self._work_loop, "reconstruction")):
            t = threading.Thread(target=target, name=f"controller-{name}", daemon=True)
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        self._stop.set()
        self._active.set()
        with self._cond:
            self._cond.notify_all()
        for t in self._threads:
            t.join(5.0)
        self._threads.clear()

    def activate(self, recorder: Any, t0_ns: int) -> None:
        """Record frames from now on into ``recorder`` with times relative to ``t0_ns``."""
        with self._cond:
            self.stats = OnlineStats()
            self.outcomes = []
            self._queue.clear()
            self._first_index = None
            self._t0_ns = t0_ns
            self._recorder = recorder
        self._active.set()

    def deactivate(self, timeout_s: float = 5.0) -> None:
        """Stop taking frames; wait (bounded) for the frame in work, and record the queued ones as dropped."""
        self._active.clear()
        with self._cond:
            recorder, self._recorder = self._recorder, None
            pending = list(self._queue)
            self._queue.clear()
        self._idle.wait(timeout_s)
        if recorder is not None:
            for record in pending:
                record.failure = "dropped: the trial ended before it was reconstructed"
                record.image = None
                self.stats.dropped += 1
                self._pair(record)
                recorder.frame(record)

    # -- threads ---------------------------------------------------------------------------------
    def _read_loop(self) -> None:
        from hal.camera import CameraEnded, CameraStalled

        while not self._stop.is_set():
            if not self._active.wait(0.2):
                continue  # between trials: leave a file source unread, a live one keeps only its newest
            try:
                frame = self.camera.read(timeout_s=self.read_timeout_s)
            except CameraStalled as exc:
                self.stats.stalls += 1
                if len(self.stats.errors) < 20:
                    self.stats.errors.append(str(exc))
                continue
            except CameraEnded as exc:
                self.stats.errors.append(str(exc))
                return
            except Exception as exc:  # a camera that fails must not take the controller down
                self.stats.errors.append(f"camera read failed: {exc}")
                time.sleep(0.05)
                continue
            recorder = self._recorder
            if recorder is None or frame.time_ns < self._t0_ns:
                continue  # taken before the trial started (a live source's buffered frame)
            if self._first_index is None:
                self._first_index = frame.index
            nan = np.full(self.history.channels, np.nan)
            record = FrameRecord(
                frame=frame.index - self._first_index,
                time_s=(frame.time_ns - self._t0_ns) / 1e9,
                setpoints_kpa=nan,
                pressures_kpa=nan.copy(),
                image=frame.image,
                failure=frame.problem,
                code=self._code(frame.image),
                arrival_ns=frame.time_ns,
            )
            self.stats.frames += 1
            dropped = None
            with self._cond:
                if len(self._queue) >= self.queue_size:
                    dropped = self._queue.popleft()
                self._queue.append(record)
                self._cond.notify()
            if dropped is not None:
                self.stats.dropped += 1
                dropped.failure = "dropped: reconstruction busy (frame queue full)"
                dropped.image = None
                self._pair(dropped)
                recorder.frame(dropped)

    def _pair(self, record: FrameRecord) -> None:
        """The commanded and measured pressures at the frame's arrival. Done when the frame is written,
        not when it arrives, so the cycles after it are in the history and it is interpolated, not
        extrapolated. A frame that arrived after the last cycle (a loop running late on a busy machine)
        waits, bounded, for the next one: holding the last sample instead would be off by a ramp's slope
        times the gap."""
        self.history.wait_covered(record.arrival_ns, PAIR_WAIT_S)
        record.setpoints_kpa, record.pressures_kpa = self.history.at(record.arrival_ns)

    def _code(self, image: np.ndarray | None) -> int | None:
        code = getattr(self.calib, "frame_code", None)
        if image is None or code is None:
            return None
        from vision.framecode import read_frame_code

        try:
            return read_frame_code(image, code)
        except Exception:
            return None

    def _work_loop(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                while not self._queue and not self._stop.is_set():
                    self._cond.wait(0.5)
                if self._stop.is_set():
                    return
                record = self._queue.popleft()
                recorder = self._recorder
                self._idle.clear()
            try:
                if recorder is None:
                    continue
                self._process(record, recorder)
            finally:
                self._idle.set()

    def _process(self, record: FrameRecord, recorder: Any) -> None:
        if self.reconstructor is not None and record.image is not None:
            try:
                rec = self.reconstructor.reconstruct(record.image, record.frame)
            except Exception as exc:  # the pipeline should not raise; if it does, record why
                rec = None
                record.failure = f"reconstruction raised {type(exc).__name__}: {exc}"
            record.reconstruction = rec
        elif self.reconstructor is None and not record.failure:
            record.failure = "reconstruction off"
        done = time.monotonic_ns()
        record.latency_ms = (done - record.arrival_ns) / 1e6
        rec = record.reconstruction
        ok = bool(rec is not None and rec.ok)
        theta = np.full(len(FINGERS), np.nan)
        phi = np.full(len(FINGERS), np.nan)
        palm = np.full(len(PALM), np.nan)
        if rec is not None:
            for i, f in enumerate(FINGERS):
                fr = rec.fingers.get(f)
                if fr is not None and fr.ok:
                    theta[i] = math.degrees(fr.theta)
                    phi[i] = math.degrees(fr.phi)
            palm = np.where(rec.palm_ok, np.degrees(rec.config.palm), np.nan)
        outcome = FrameOutcome(record.frame, record.code, ok, theta, phi, palm, record.latency_ms)
        self._pair(record)
        if rec is not None:
            self.stats.reconstructed += int(ok)
            self.stats.latencies_ms.append(record.latency_ms)
        self.outcomes.append(outcome)
        recorder.frame(record)
        self.on_result(record, outcome)
