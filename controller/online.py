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
import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.sync import SampleHistory
from hal.camera import CameraEnded, CameraStalled, Frame
from vision.frame_record import FrameRecord
from vision.framecode import read_frame_code

#: How long a frame that arrived after the latest control cycle waits for the next one before it is
#: paired with the latest (s): longer than a late cycle on a busy machine, short beside a lost link.
PAIR_WAIT_S = 0.2


@dataclass
class OnlineStats:
    frames: int = 0
    reconstructed: int = 0
    dropped: int = 0
    stalls: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Taken:
    """A camera frame taken for the trial, waiting for the worker: its index in the trial, its time since
    the trial's start (s) and the frame-index code read from its image (simulated camera) or None."""

    index: int
    time_s: float
    code: int | None
    frame: Frame


class OnlineReconstruction:
    """Runs while the camera is open; frames are recorded only while :meth:`activate` is in effect.

    ``on_result(FrameRecord)`` is called from the worker thread for every frame it reconstructed or tried
    to (the runner publishes the event and keeps the latest angles for wait conditions). ``outcomes`` keeps
    those records, without their detections, for the comparison with ground truth.
    """

    def __init__(
        self,
        camera: Any,
        reconstructor: Any,
        history: SampleHistory,
        on_result: Callable[[FrameRecord], None],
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
        self.outcomes: list[FrameRecord] = []
        self._queue: collections.deque[_Taken] = collections.deque()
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
            for taken in pending:
                self._drop(taken, recorder, "dropped: the trial ended before it was reconstructed")

    # -- threads ---------------------------------------------------------------------------------
    def _read_loop(self) -> None:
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
            index = frame.index - self._first_index
            taken = _Taken(index, (frame.time_ns - self._t0_ns) / 1e9, self._code(frame.image), frame)
            recorder.expect(index)  # its row comes before those of the frames after it
            if frame.jpeg is not None:  # every frame as it arrived, whatever becomes of it below
                recorder.raw_frame(index, taken.time_s, frame.jpeg)
            self.stats.frames += 1
            dropped = None
            with self._cond:
                if len(self._queue) >= self.queue_size:
                    dropped = self._queue.popleft()
                self._queue.append(taken)
                self._cond.notify()
            if dropped is not None:
                self._drop(dropped, recorder, "dropped: reconstruction busy (frame queue full)")

    def _drop(self, taken: _Taken, recorder: Any, reason: str) -> None:
        """A frame that will not be reconstructed: counted, and recorded with its pressures and why."""
        self.stats.dropped += 1
        record = FrameRecord.failed(taken.index, reason)
        self._pair(record, taken)
        recorder.frame(record)

    def _pair(self, record: FrameRecord, taken: _Taken) -> None:
        """The commanded and measured pressures at the frame's arrival. Done when the frame is written,
        not when it arrives, so the cycles after it are in the history and it is interpolated, not
        extrapolated. A frame that arrived after the last cycle (a loop running late on a busy machine)
        waits, bounded, for the next one: holding the last sample instead would be off by a ramp's slope
        times the gap. Also the frame's time and code."""
        arrival_ns = taken.frame.time_ns
        self.history.wait_covered(arrival_ns, PAIR_WAIT_S)
        record.setpoints_kpa, record.pressures_kpa = self.history.at(arrival_ns)
        record.time_s = taken.time_s
        record.code = taken.code

    def _code(self, image: np.ndarray | None) -> int | None:
        code = getattr(self.calib, "frame_code", None)
        if image is None or code is None:
            return None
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
                taken = self._queue.popleft()
                recorder = self._recorder
                self._idle.clear()
            try:
                if recorder is None:
                    continue
                self._process(taken, recorder)
            finally:
                self._idle.set()

    def _process(self, taken: _Taken, recorder: Any) -> None:
        frame = taken.frame
        ran = self.reconstructor is not None and frame.image is not None
        if ran:
            try:
                record = self.reconstructor.reconstruct(frame.image, taken.index)
            except Exception as exc:  # the pipeline should not raise; if it does, record why
                ran = False
                record = FrameRecord.failed(taken.index, f"reconstruction raised {type(exc).__name__}: {exc}")
            else:
                record.failure = frame.problem or record.failure
        else:
            off = "reconstruction off" if self.reconstructor is None else "not reconstructed"
            record = FrameRecord.failed(taken.index, frame.problem or off)
        record.latency_ms = (time.monotonic_ns() - frame.time_ns) / 1e6
        self._pair(record, taken)
        if ran:
            self.stats.reconstructed += int(record.ok)
            self.stats.latencies_ms.append(record.latency_ms)
        self.outcomes.append(dataclasses.replace(record, detections=None, tips={}))
        recorder.frame(record, frame.image)
        self.on_result(record)
