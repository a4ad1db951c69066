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
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.sync import SampleHistory
from hal.camera import CORRUPT, CameraEnded, CameraStalled, Frame, decode_jpeg
from vision.frame_record import FrameRecord
from vision.framecode import read_frame_code

#: The failure of a frame the camera source received and overwrote before the reader took it.
OVERWRITTEN = "dropped: overwritten in the camera's buffer before it was read"

#: How long a frame that arrived after the latest control cycle waits for the next one before it is
#: paired with the latest (s): longer than a late cycle on a busy machine, short beside a lost link.
PAIR_WAIT_S = 0.2
#: a camera's exposure stamp is used only this close before its frame's arrival (s): a larger gap, or a
#: stamp after the arrival, is a camera on another clock than this machine's
EXPOSURE_MAX_AGE_S = 5.0


@dataclass
class OnlineStats:
    frames: int = 0
    reconstructed: int = 0
    dropped: int = 0
    stalls: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    #: per stage of a frame's way from arrival to its pose (:data:`STAGES`), ms, one value per frame taken
    stages_ms: dict[str, list[float]] = field(default_factory=dict)

    def stage(self, name: str, ms: float) -> None:
        self.stages_ms.setdefault(name, []).append(ms)


#: The stages :class:`OnlineStats` times, in a frame's order (ms each): ``decode`` (the camera's thread
#: decoding the JPEG, when it does), ``camera_buffer`` (waiting in the camera source's buffer for the
#: reader), ``reader`` (the reader's own work: frame code, raw stream, queueing), ``queue`` (waiting for
#: the worker), ``reconstruct`` (the worker's call, all of it), within it ``to_child`` / ``from_child`` (the
#: pipe to and from the reconstruction's process), ``pipeline`` (the Reconstructor's own stages, wall) and
#: ``child_cpu`` (the reconstruction process's CPU time for the frame), ``latency`` (arrival to pose),
#: then ``deliver`` (the pose handed to the loop and the observers) and ``pair`` (the pressures at the
#: frame's arrival, which may wait for the control cycle after it). The recorder adds its ``log_*``.
STAGES = (
    "decode",
    "camera_buffer",
    "reader",
    "queue",
    "reconstruct",
    "to_child",
    "pipeline",
    "child_cpu",
    "from_child",
    "latency",
    "deliver",
    "pair",
)


def frame_code_of(image: np.ndarray | None, code: Any) -> int | None:
    """The frame index written in ``image``'s frame-code strip ``code`` (a calibration's ``frame_code``), or
    None without an image, a strip, or a readable code."""
    if image is None or code is None:
        return None
    try:
        return read_frame_code(image, code)
    except Exception:
        return None


def reconstruct_jpeg(reconstructor: Any, jpeg: bytes, index: int | None, code: Any) -> FrameRecord:
    """The record of a camera's JPEG bytes, decoded here (``timings_ms["decode_ms"]``; a frame that does not
    decode is a failed record, ``hal.camera.CORRUPT``), with the frame code read from the decoded pixels:
    where an undecoded frame is reconstructed, in this process or the reconstruction's own."""
    t = time.perf_counter()
    image = decode_jpeg(jpeg)
    decode_ms = (time.perf_counter() - t) * 1e3
    if image is None:
        return FrameRecord.failed(index, CORRUPT, {"decode_ms": decode_ms})
    record = reconstructor.reconstruct(image, index)
    record.timings_ms["decode_ms"] = decode_ms
    record.code = frame_code_of(image, code)
    return record


@dataclass(frozen=True)
class _Taken:
    """A camera frame taken for the trial, waiting for the worker: its index in the trial, its time since
    the trial's start (s) and the frame-index code read from its image (simulated camera) or None."""

    index: int
    time_s: float
    code: int | None
    frame: Frame
    read_ns: int = 0  # time.monotonic_ns() when the reader had it from the camera
    queued_ns: int = 0  # ... and when it was queued for the worker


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
        self._last_index: int | None = None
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
            self._first_index = self._last_index = None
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
                read_ns = time.monotonic_ns()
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
            self._overwritten(index, recorder)
            taken = _Taken(
                index, (frame.time_ns - self._t0_ns) / 1e9, self._code(frame.image), frame, read_ns
            )
            recorder.expect(index)  # its row comes before those of the frames after it
            if frame.jpeg is not None:  # every frame as it arrived, whatever becomes of it below
                recorder.raw_frame(index, taken.time_s, frame.jpeg, self._exposure_s(frame))
            self.stats.frames += 1
            dropped = None
            with self._cond:
                if len(self._queue) >= self.queue_size:
                    dropped = self._queue.popleft()
                self._queue.append(dataclasses.replace(taken, queued_ns=time.monotonic_ns()))
                self._cond.notify()
            if dropped is not None:
                self._drop(dropped, recorder, "dropped: reconstruction busy (frame queue full)")

    def _overwritten(self, index: int, recorder: Any) -> None:
        """Frames the camera source received and overwrote before this reader took them (its buffer was
        full): dropped too, each with a row whose time is not known (empty), and counted."""
        last, self._last_index = self._last_index, index
        for missing in range(last + 1 if last is not None else index, index):
            self.stats.frames += 1
            self.stats.dropped += 1
            recorder.frame(FrameRecord.failed(missing, OVERWRITTEN))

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
        record.exposure_s = self._exposure_s(taken.frame)
        if taken.code is not None:  # else read where the frame was decoded, if it was
            record.code = taken.code

    def _exposure_s(self, frame: Frame) -> float:
        """The frame's exposure (s since the trial's start) where the camera stamped it on this machine's
        clock (hal.jpeg_stamp), else NaN: a stamp after the frame's arrival, or more than
        EXPOSURE_MAX_AGE_S before it, is on some other clock and not used."""
        exposure = frame.exposure_ns
        if not exposure or not 0 <= frame.time_ns - exposure <= EXPOSURE_MAX_AGE_S * 1e9:
            return math.nan
        return (exposure - self._t0_ns) / 1e9

    def _code(self, image: np.ndarray | None) -> int | None:
        return frame_code_of(image, getattr(self.calib, "frame_code", None))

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
        start_ns = time.monotonic_ns()
        encoded = frame.image is None and frame.jpeg is not None and not frame.problem
        ran = self.reconstructor is not None and (frame.image is not None or encoded)
        if ran:
            try:
                record = self._reconstruct(frame, taken.index)
            except Exception as exc:  # the pipeline should not raise; if it does, record why
                ran = False
                record = FrameRecord.failed(taken.index, f"reconstruction raised {type(exc).__name__}: {exc}")
            else:
                record.failure = frame.problem or record.failure
        else:
            off = "reconstruction off" if self.reconstructor is None else "not reconstructed"
            record = FrameRecord.failed(taken.index, frame.problem or off)
        done_ns = time.monotonic_ns()
        record.latency_ms = (done_ns - frame.time_ns) / 1e6
        record.time_s = taken.time_s
        record.exposure_s = self._exposure_s(frame)  # before the pose goes out: its capture time
        # the pose first: neither the loop nor an observer needs the pressures, which may wait for the
        # control cycle after the frame, nor the recording, which is not in a hurry
        self.on_result(record)
        delivered_ns = time.monotonic_ns()
        self._pair(record, taken)
        if ran:
            self.stats.reconstructed += int(record.ok)
            self.stats.latencies_ms.append(record.latency_ms)
            self._time_stages(taken, record, start_ns, done_ns, delivered_ns)
        self.outcomes.append(dataclasses.replace(record, detections=None, tips={}))
        # the camera's own JPEG bytes for the recording when it has them (no decoding, no encoding again)
        recorder.frame(
            record, frame.jpeg if frame.jpeg is not None and record.failure != CORRUPT else frame.image
        )

    def _reconstruct(self, frame: Frame, index: int) -> FrameRecord:
        """The frame's record; an undecoded frame is decoded by the reconstructor's process when it has
        one (``reconstruct_jpeg``, :class:`controller.reconstruct_proc.ProcessReconstructor`), else here."""
        if frame.image is not None:
            return self.reconstructor.reconstruct(frame.image, index)
        assert frame.jpeg is not None
        if hasattr(self.reconstructor, "reconstruct_jpeg"):
            return self.reconstructor.reconstruct_jpeg(frame.jpeg, index)
        return reconstruct_jpeg(
            self.reconstructor, frame.jpeg, index, getattr(self.calib, "frame_code", None)
        )

    def _time_stages(self, taken: _Taken, record: FrameRecord, start: int, done: int, delivered: int) -> None:
        """The frame's stages (:data:`STAGES`) into the stats, ms."""
        frame, stage = taken.frame, self.stats.stage
        if frame.decoded_ns:  # in the camera's thread
            stage("decode", (frame.decoded_ns - frame.time_ns) / 1e6)
        elif "decode_ms" in record.timings_ms:  # where it was reconstructed
            stage("decode", record.timings_ms["decode_ms"])
        stage("camera_buffer", (taken.read_ns - (frame.decoded_ns or frame.time_ns)) / 1e6)
        stage("reader", (taken.queued_ns - taken.read_ns) / 1e6)
        stage("queue", (start - taken.queued_ns) / 1e6)
        stage("reconstruct", (done - start) / 1e6)
        for name in ("to_child", "child_cpu", "from_child"):
            if f"{name}_ms" in record.timings_ms:
                stage(name, record.timings_ms[f"{name}_ms"])
        if "total_ms" in record.timings_ms:
            stage("pipeline", record.timings_ms["total_ms"])
        stage("latency", record.latency_ms)
        stage("deliver", (delivered - done) / 1e6)
        stage("pair", (time.monotonic_ns() - delivered) / 1e6)
