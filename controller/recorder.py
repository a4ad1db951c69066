"""The run folder of one trial: ``trial.rrd``, ``samples.csv``, ``frames.csv``, ``events.csv``, ``summary.json``.

The control loop and the reconstruction worker only enqueue (:meth:`Recorder.sample`, :meth:`frame`,
:meth:`event`); a writer thread appends the rows and logs to rerun twice per ``flush_interval_s`` and
flushes both, so a crash (even SIGKILL) loses at most ``flush_interval_s`` (the other half of it covers the
cycle in flight and the batch being written; frames: at most the reorder window). ``summary.json`` is
written when the folder opens (``"complete": false``), again once the trial's clock is known (``clock``:
its time zero on the machine's monotonic clock, so another process's log lines up with ``time_s`` even
after a crash) and when it closes. A recording cut by a crash has no footer: ``analysis.recovery``
repairs it with rerun's own tool when the folder is next opened.

frames.csv rows are written in frame order: a frame announced with :meth:`Recorder.expect` (the online
reconstruction does so when it takes a frame) holds back the rows of later frames until its own record
arrives, for at most ``reorder_window_s``.

Tables (docs/run-folder.md; empty cell = no value):

- ``samples.csv``: ``cycle, time_s, state``, then ``{C}_setpoint_kpa, {C}_pressure_kpa, {C}_output`` per channel;
- ``frames.csv``: :func:`vision.frame_record.frame_row`'s columns, ``frame, time_s, ok, failure``,
  ``{C}_pressure_kpa, {C}_setpoint_kpa``, per finger ``{F}_theta_deg, {F}_phi_deg, {F}_tip_x_mm,
  {F}_tip_y_mm, {F}_tip_z_mm, {F}_ok``, ``{P}_phi_deg``;
- ``events.csv``: ``time_s, kind, name, detail`` with kind one of state, step, mark, fault, info.

Recording (rerun-sdk 0.41): timelines ``time`` (duration since trial start), ``cycle`` and ``frame``;
``rig/setpoint_kpa/{C}``, ``rig/pressure_kpa/{C}``, ``rig/output_kpa/{C}`` scalars; ``runner/state``,
``runner/steps``, ``runner/faults`` text logs and ``runner/state_code``; every frame (camera, detections,
3D hand, angles, residuals, latency) and the blueprint through :mod:`vision.rerun_log`.
"""

from __future__ import annotations

import collections
import csv
import heapq
import io
import itertools
import math
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from analysis.recovery import lock_as_writer
from controller.events import RunnerState
from controller.summary import build_summary, stage_figures
from controller.summary import write_summary as write_summary_file
from hal.raw_stream import FOLDER as RAW_FOLDER
from hal.raw_stream import RawStreamWriter
from kinematics.names import CHANNELS
from vision.frame_record import FrameRecord, frame_outcome, frame_row, frames_table
from vision.rerun_log import FrameLogger, open_recording

APPLICATION_ID = "softhand"
EVENT_KINDS = ("state", "step", "mark", "fault", "info", "angle")
STATE_CODES = {s: i for i, s in enumerate(RunnerState)}


def sample_columns() -> list[str]:
    cols = ["cycle", "time_s", "state"]
    for c in CHANNELS:
        cols += [f"{c}_setpoint_kpa", f"{c}_pressure_kpa", f"{c}_output"]
    return cols


def _cell(x: float, digits: int = 4) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


@dataclass
class _Counts:
    samples: int = 0
    frames: int = 0
    reconstructed: int = 0
    dropped: int = 0  # never reconstructed: the reconstruction was busy
    failed: int = 0  # reconstructed with no pose (or no usable image)
    events: int = 0


class Recorder:
    """Writes one run folder. ``calib`` (a :class:`vision.calib.Calibration`) places the detections in the
    recording; ``image_every`` logs every n-th camera image (0: none); a frame waits at most
    ``reorder_window_s`` (and behind at most ``reorder_max`` held rows) for an earlier expected one.
    ``flush_interval_s`` is the promise, s: a crash loses at most that much of the samples and events
    (the writer flushes every half of it); ``live_url`` (a live viewer's ``rerun+http://.../proxy``) gets
    the recording as it is written, beside trial.rrd."""

    def __init__(
        self,
        run_dir: str | Path,
        *,
        trial: Any = None,
        rig: Any = None,
        calib: Any = None,
        flush_interval_s: float = 0.2,
        image_every: int = 1,
        rrd: bool = True,
        reorder_window_s: float = 2.0,
        reorder_max: int = 256,
        live_url: str | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.trial = trial
        self.rig = rig
        self.calib = calib
        self.flush_interval_s = float(flush_interval_s)
        self.image_every = image_every
        self.reorder_window_s = float(reorder_window_s)
        self.reorder_max = int(reorder_max)
        self.recording_id = str(uuid.uuid4())
        self.counts = _Counts()
        self.faults: list[dict[str, Any]] = []
        self.extra: dict[str, Any] = {}
        self._rrd = rrd
        self.live_url = live_url  # a live viewer's gRPC address: the recording streams there too
        self._samples: collections.deque = collections.deque()
        self._frames: collections.deque = collections.deque()
        self._events: collections.deque = collections.deque()
        self._raw: collections.deque = collections.deque()  # (frame, time_s, jpeg bytes)
        self._raw_writer: RawStreamWriter | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._open = False
        self._closed = False
        self.started_wall = time.time()
        self.rec: rr.RecordingStream | None = None
        self._frame_logger: FrameLogger | None = None
        # frames announced and not yet recorded (any thread, under _order); rows held back in frame order
        # (writer thread only): (frame, tie-break, record, image, monotonic time it was handed over)
        self._order = threading.Lock()
        self._expected: set[int] = set()
        self._held: list[tuple[int, int, FrameRecord, np.ndarray | bytes | None, float]] = []
        self._tie = itertools.count()
        # the trial's time zero on time.monotonic_ns(), as the records show it (writer thread only reads)
        self._t0 = _TimeZero()
        #: the recording's own stages of each frame, ms: ``log_wait`` (handed over → logged to rerun: the
        #: flush schedule and the reorder window) and ``log_cpu`` (the writer thread's CPU time logging it)
        self.stages_ms: dict[str, list[float]] = {}

    # -- lifecycle --------------------------------------------------------------------------------
    def open(self) -> Recorder:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        # unbuffered binary files: each flush is one write() of whole rows, so a crash (even SIGKILL)
        # leaves complete rows up to the last flush, never half a line
        self._files = {
            k: (self.run_dir / f"{k}.csv").open("wb", buffering=0) for k in ("samples", "frames", "events")
        }
        # held until close (or the process's end, however it ends): a live folder is told from a crashed
        # one, and analysis.recovery never repairs a recording still being written
        lock_as_writer(self._files["samples"])
        self._buffers = {k: io.StringIO() for k in self._files}
        self._writers = {k: csv.writer(b, lineterminator="\n") for k, b in self._buffers.items()}
        self._writers["frames"] = frames_table(self._buffers["frames"])
        self._writers["samples"].writerow(sample_columns())
        self._writers["events"].writerow(["time_s", "kind", "name", "detail"])
        self._flush_files()
        if self.trial is not None and getattr(self.trial, "text", ""):
            (self.run_dir / "trial.toml").write_text(self.trial.text, encoding="utf-8")
        if self._rrd:
            self.rec = open_recording(
                self.run_dir / "trial.rrd", APPLICATION_ID, self.recording_id, self.calib, self.live_url
            )
            self._frame_logger = FrameLogger(self.rec, self.calib, image_every=self.image_every)
        self.write_summary(complete=False)
        self._open = True
        self._thread = threading.Thread(target=self._run, name="controller-recorder", daemon=True)
        self._thread.start()
        return self

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Write what is queued, flush, close the recording, write the final summary. Idempotent."""
        if not self._open or self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(30.0)
        self._drain(final=True)
        if summary:
            self.extra.update(summary)
        camera = self.extra.get("camera")
        if isinstance(camera, dict) and self.stages_ms:
            camera.setdefault("stages_ms", {}).update(stage_figures(self.stages_ms))
        if self._raw_writer is not None:
            self._raw_writer.close()
        if self.rec is not None:
            self.rec.flush(timeout_sec=10.0)
            self.rec.disconnect()
        self.write_summary(complete=True)
        # last: closing samples.csv lets go of the writer's lock, once the footer and summary are written
        for f in self._files.values():
            f.close()

    # -- producers (any thread, never block) --------------------------------------------------------
    def sample(
        self, cycle: int, t_s: float, state: RunnerState, sp: np.ndarray, p: np.ndarray, out: np.ndarray
    ) -> None:
        self._t0.seen(t_s)
        self._samples.append((cycle, t_s, state, sp, p, out))

    def event(self, t_s: float, kind: str, name: str, detail: str = "") -> None:
        if kind not in EVENT_KINDS:
            raise ValueError(f"event kind {kind!r} is not one of {', '.join(EVENT_KINDS)}")
        if kind == "state":  # stamped with the time they happen (a step's event carries its plan's)
            self._t0.seen(t_s)
        if kind == "fault":
            self.faults.append({"time_s": round(t_s, 6), "reason": detail or name})
        if kind == "angle":  # blocked fingers, vision-loss holds: in the summary's angle_control
            control = self.extra.setdefault("angle_control", {"blocked": [], "notes": []})
            finger, _, what = name.partition(":")
            note = {"time_s": round(t_s, 6), "finger": finger, "kind": what, "message": detail}
            control["blocked" if what == "blocked" else "notes"].append(note)
        self._events.append((t_s, kind, name, detail))

    def expect(self, frame: int) -> None:
        """Frame ``frame`` will be recorded: later frames' rows wait for it (bounded by the window)."""
        with self._order:  # a set insertion; the writer holds the lock as briefly
            self._expected.add(frame)

    def frame(self, record: FrameRecord, image: np.ndarray | bytes | None = None) -> None:
        """Record one frame; ``image`` (H, W, 3) BGR or the camera's JPEG bytes, logged to the recording
        when given (:meth:`vision.rerun_log.FrameLogger.log`)."""
        self._frames.append((record, image, time.monotonic()))

    def raw_frame(self, frame: int, time_s: float, jpeg: bytes, exposure_s: float = math.nan) -> None:
        """Keep one camera frame as it arrived (``camera/``, hal.raw_stream): every frame, dropped or not,
        with its arrival and its exposure (s since the trial's start; NaN where the camera did not stamp it)."""
        self._raw.append((frame, time_s, jpeg, exposure_s))

    # -- the writer thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        # a fixed schedule, counted from the start: the drain's own time does not stretch the period (a late
        # drain skips to the next slot instead of bunching up). Half the promise: a kill just before a flush
        # loses that period, the cycle in flight and the batch being written
        period = self.flush_interval_s / 2
        start = time.monotonic()
        while not self._stop.wait(max(next_flush(start, period, time.monotonic()) - time.monotonic(), 0.0)):
            self._drain()

    def _drain(self, final: bool = False) -> None:
        with self._lock:
            samples = _pop_all(self._samples)
            events = _pop_all(self._events)
            frames = self._release(_pop_all(self._frames), final)
            raw = _pop_all(self._raw)
            if raw:
                if self._raw_writer is None:  # made with the first frame: a run without a camera has none
                    self._raw_writer = RawStreamWriter(self.run_dir / RAW_FOLDER, _calib_text(self.calib))
                for frame, t_s, jpeg, exposure_s in raw:
                    self._raw_writer.write(frame, t_s, jpeg, exposure_s)
                self._raw_writer.flush()  # the stream before the tables that name its frames
            if not (samples or events or frames):
                return
            # the tables first, and in the files, before rerun gets the same batch: a crash between the
            # two leaves the CSV ahead of trial.rrd, never behind it
            self._write_sample_rows(samples)
            self._write_event_rows(events)
            for record, _, _ in frames:
                self._write_frame_row(record)
            self._flush_files()
            if self.rec is not None:
                self._log_samples(samples)
                self._log_events(events)
                if self._frame_logger is not None and frames:
                    cpu = time.thread_time()
                    for record, image, _ in frames:
                        self._frame_logger.log(record, image)
                    cpu_ms = (time.thread_time() - cpu) * 1e3 / len(frames)
                    for _, _, since in frames:
                        self._stage("log_cpu", cpu_ms)
                        self._stage("log_wait", (time.monotonic() - since) * 1e3)
                # hand the batch to rerun's file sink now (non-blocking), so a crash loses half an interval
                self.rec.flush(timeout_sec=0.0)
            if not final and self._t0.news():
                self.write_summary(complete=False)  # the clock, so a crash leaves it in the folder

    def _release(
        self, arrived: list[tuple[FrameRecord, np.ndarray | bytes | None, float]], final: bool
    ) -> list[tuple[FrameRecord, np.ndarray | bytes | None, float]]:
        """The held rows that may be written now, in frame order: those before every frame still expected,
        those held past the window (or beyond ``reorder_max``), and all of them at the end."""
        for record, image, since in arrived:
            k = -1 if record.frame is None else record.frame
            heapq.heappush(self._held, (k, next(self._tie), record, image, since))
        with self._order:
            self._expected.difference_update(r.frame for r, _, _ in arrived)
            waiting = min(self._expected, default=None)
        now = time.monotonic()
        out = []
        while self._held:
            k, _, record, image, since = self._held[0]
            hold = waiting is not None and k > waiting and not final
            if hold and now - since < self.reorder_window_s and len(self._held) <= self.reorder_max:
                break
            heapq.heappop(self._held)
            out.append((record, image, since))
        return out

    def _stage(self, name: str, ms: float) -> None:
        self.stages_ms.setdefault(name, []).append(ms)

    def _flush_files(self) -> None:
        for k, buf in self._buffers.items():
            text = buf.getvalue()
            if text:
                view = memoryview(text.encode("utf-8"))
                while view:
                    view = view[self._files[k].write(view) :]
                buf.seek(0)
                buf.truncate()

    def _write_sample_rows(self, samples: list) -> None:
        w = self._writers["samples"]
        for cycle, t_s, state, sp, p, out in samples:
            row: list[Any] = [cycle, f"{t_s:.6f}", state.value]
            for i in range(len(CHANNELS)):
                row += [_cell(sp[i], 3), _cell(p[i], 3), _cell(out[i], 3)]
            w.writerow(row)
        self.counts.samples += len(samples)

    def _log_samples(self, samples: list) -> None:
        """The batch's pressures and states as rerun columns (``rig/*``, ``runner/state_code``)."""
        if not samples or self.rec is None:
            return
        t = np.array([s[1] for s in samples])
        cycles = np.array([s[0] for s in samples], dtype=np.int64)
        codes = np.array([STATE_CODES[s[2]] for s in samples], dtype=float)
        # the batch's time columns, made once for every entity that has all its values (most of them):
        # making them is a third of each send_columns call's cost
        every = [rr.TimeColumn("time", duration=t), rr.TimeColumn("cycle", sequence=cycles)]
        for key, k in (("setpoint_kpa", 3), ("pressure_kpa", 4), ("output_kpa", 5)):
            values = np.array([s[k] for s in samples], dtype=float)
            for i, c in enumerate(CHANNELS):
                col = values[:, i]
                ok = np.isfinite(col)
                if not ok.any():
                    continue
                indexes = every
                if not ok.all():
                    indexes = [
                        rr.TimeColumn("time", duration=t[ok]),
                        rr.TimeColumn("cycle", sequence=cycles[ok]),
                    ]
                self.rec.send_columns(
                    f"rig/{key}/{c}", indexes=indexes, columns=rr.Scalars.columns(scalars=col[ok])
                )
        self.rec.send_columns("runner/state_code", indexes=every, columns=rr.Scalars.columns(scalars=codes))

    def _write_event_rows(self, events: list) -> None:
        w = self._writers["events"]
        for t_s, kind, name, detail in events:
            w.writerow([f"{t_s:.6f}", kind, name, detail])
        self.counts.events += len(events)

    def _log_events(self, events: list) -> None:
        """The batch's events as rerun text logs (``runner/state``, ``runner/faults``, ``runner/steps``)."""
        if self.rec is None:
            return
        for t_s, kind, name, detail in events:
            self.rec.reset_time()
            self.rec.set_time("time", duration=max(float(t_s), 0.0))
            entity = {"state": "runner/state", "fault": "runner/faults"}.get(kind, "runner/steps")
            level = {"fault": "ERROR", "state": "INFO", "mark": "INFO"}.get(kind, "DEBUG")
            text = f"{kind} {name}" + (f": {detail}" if detail else "")
            self.rec.log(entity, rr.TextLog(text, level=level))

    def _write_frame_row(self, record: FrameRecord) -> None:
        self._writers["frames"].writerow(frame_row(record))
        self.counts.frames += 1
        outcome = frame_outcome(record.ok, record.failure)
        setattr(self.counts, outcome, getattr(self.counts, outcome) + 1)

    # -- summary -------------------------------------------------------------------------------------
    def write_summary(self, complete: bool) -> None:
        if self._t0.ns is not None:
            self.extra["clock"] = self._t0.summary()
        summary = build_summary(
            complete=complete,
            application_id=APPLICATION_ID,
            recording_id=self.recording_id,
            started_wall=self.started_wall,
            trial=self.trial,
            rig=self.rig,
            counts=vars(self.counts),
            faults=self.faults,
            extra=self.extra,
        )
        write_summary_file(self.run_dir, summary)


class _TimeZero:
    """The trial's time zero on ``time.monotonic_ns()`` (the machine's one clock), from the records: each
    record made at ``t_s`` and handed over now says time zero is at most ``now - t_s``; the least of those
    is late only by the time from a record's making to its hand-over (the state change at the start is
    handed over in the same cycle, so well under a millisecond as a rule). Any thread."""

    #: a later, smaller bound is written to summary.json only when it is this much earlier, ns
    SIGNIFICANT_NS = 1_000_000

    def __init__(self) -> None:
        self.ns: int | None = None
        self._written: int | None = None

    def seen(self, t_s: float) -> None:
        bound = time.monotonic_ns() - round(t_s * 1e9)
        if self.ns is None or bound < self.ns:  # a race between two threads keeps a valid bound either way
            self.ns = bound

    def news(self) -> bool:
        """Whether the bound is new or has moved by a significant amount since the last call said so."""
        ns = self.ns
        if ns is None or (self._written is not None and self._written - ns < self.SIGNIFICANT_NS):
            return False
        self._written = ns
        return True

    def summary(self) -> dict[str, Any]:
        return {"source": "time.monotonic_ns", "time_zero_ns": self.ns}


def _calib_text(calib: Any) -> str | None:
    """The text of the calibration file in force, for ``camera/calib.toml`` (None without one on disk)."""
    path = Path(getattr(calib, "source", "") or "")
    try:
        return path.read_text(encoding="utf-8") if path.is_file() else None
    except OSError:
        return None


def next_flush(start: float, period: float, now: float) -> float:
    """The first flush time after ``now`` on the schedule ``start + k·period`` (s, k ≥ 1)."""
    return start + (math.floor((now - start) / period) + 1) * period


def _pop_all(d: collections.deque) -> list:
    out = []
    while True:
        try:
            out.append(d.popleft())
        except IndexError:
            return out
