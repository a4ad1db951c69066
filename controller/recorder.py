"""The run folder of one trial: ``trial.rrd``, ``samples.csv``, ``frames.csv``, ``events.csv``, ``summary.json``.

The control loop and the reconstruction worker only enqueue (:meth:`Recorder.sample`, :meth:`frame`,
:meth:`event`); a writer thread appends the rows and logs to rerun every ``flush_interval_s`` and flushes
both, so a crash (even SIGKILL) loses at most the last interval. ``summary.json`` is written when the
folder opens (``"complete": false``) and rewritten when it closes.

Tables (DESIGN.md "Files"; empty cell = no value):

- ``samples.csv``: ``cycle, time_s, state``, then ``{C}_setpoint_kpa, {C}_pressure_kpa, {C}_output`` per channel;
- ``frames.csv``: ``frame, time_s, ok, failure``, ``{C}_pressure_kpa, {C}_setpoint_kpa``, per finger
  ``{F}_theta_deg, {F}_phi_deg, {F}_tip_x_mm, {F}_tip_y_mm, {F}_tip_z_mm, {F}_ok``, ``{P}_phi_deg``;
- ``events.csv``: ``time_s, kind, name, detail`` with kind one of state, step, mark, fault, info.

Recording (rerun-sdk 0.41): timelines ``time`` (duration since trial start), ``cycle`` and ``frame``;
``rig/setpoint_kpa/{C}``, ``rig/pressure_kpa/{C}``, ``rig/output_kpa/{C}`` scalars; ``runner/state``,
``runner/steps``, ``runner/faults`` text logs and ``runner/state_code``; the camera, detections, 3D hand and
angles through :class:`vision.rerun_log.ReconstructionLogger`, plus ``camera/views/{view}/region`` (static) and
``camera/views/{view}/tips`` (detections per view), ``vision/residual_mm/{F}`` and ``vision/latency_ms``;
a default blueprint (:func:`blueprint`).
"""

from __future__ import annotations

import collections
import csv
import io
import math
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from controller.events import RunnerState
from controller.summary import build_summary
from controller.summary import write_summary as write_summary_file
from kinematics.names import CHANNELS, FINGERS, PALM, frame_columns

APPLICATION_ID = "softhand"
EVENT_KINDS = ("state", "step", "mark", "fault", "info")
STATE_CODES = {s: i for i, s in enumerate(RunnerState)}


def sample_columns() -> list[str]:
    cols = ["cycle", "time_s", "state"]
    for c in CHANNELS:
        cols += [f"{c}_setpoint_kpa", f"{c}_pressure_kpa", f"{c}_output"]
    return cols


def _cell(x: float, digits: int = 4) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


@dataclass
class FrameRecord:
    """One camera frame for the tables and the recording: ``frame`` index, ``time_s`` since trial start,
    paired ``setpoints_kpa``/``pressures_kpa`` (9,), the ``reconstruction`` (a
    :class:`vision.reconstruct.Reconstruction`) or None, ``image`` (H, W, 3) BGR or None, ``failure``."""

    frame: int
    time_s: float
    setpoints_kpa: np.ndarray
    pressures_kpa: np.ndarray
    reconstruction: Any = None
    image: np.ndarray | None = None
    failure: str = ""
    code: int | None = None
    latency_ms: float = float("nan")
    arrival_ns: int = 0


@dataclass
class _Counts:
    samples: int = 0
    frames: int = 0
    reconstructed: int = 0
    events: int = 0
    flushes: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def blueprint() -> rrb.Blueprint:
    """The default layout: camera and 3D hand on the left, pressures and angles over time on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera", name="camera"),
                rrb.Spatial3DView(
                    origin="hand", contents=["hand/frame/**", "hand/pose/**"], name="hand (mm)"
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="rig/pressure_kpa", name="measured pressure (kPa)"),
                rrb.TimeSeriesView(origin="rig/setpoint_kpa", name="setpoint (kPa)"),
                rrb.TimeSeriesView(
                    origin="hand", contents=[f"hand/{f}/**" for f in FINGERS], name="fingers (deg)"
                ),
                rrb.TextLogView(origin="runner", name="runner"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="time"),
        collapse_panels=True,
    )


class Recorder:
    """Writes one run folder. ``calib`` (a :class:`vision.calib.Calibration`) enables the camera/hand
    logging; ``image_every`` logs every n-th camera image (0: none)."""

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
    ) -> None:
        self.run_dir = Path(run_dir)
        self.trial = trial
        self.rig = rig
        self.calib = calib
        self.flush_interval_s = float(flush_interval_s)
        self.image_every = image_every
        self.recording_id = str(uuid.uuid4())
        self.counts = _Counts()
        self.faults: list[dict[str, Any]] = []
        self.extra: dict[str, Any] = {}
        self._rrd = rrd
        self._samples: collections.deque = collections.deque()
        self._frames: collections.deque = collections.deque()
        self._events: collections.deque = collections.deque()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._open = False
        self._closed = False
        self.started_wall = time.time()
        self.rec: rr.RecordingStream | None = None
        self._frame_logger: Any = None

    # -- lifecycle --------------------------------------------------------------------------------
    def open(self) -> Recorder:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        # unbuffered binary files: each flush is one write() of whole rows, so a crash (even SIGKILL)
        # leaves complete rows up to the last flush, never half a line
        self._files = {
            k: (self.run_dir / f"{k}.csv").open("wb", buffering=0) for k in ("samples", "frames", "events")
        }
        self._buffers = {k: io.StringIO() for k in self._files}
        self._writers = {k: csv.writer(b, lineterminator="\n") for k, b in self._buffers.items()}
        self._writers["samples"].writerow(sample_columns())
        self._writers["frames"].writerow(frame_columns())
        self._writers["events"].writerow(["time_s", "kind", "name", "detail"])
        self._flush_files()
        if self.trial is not None and getattr(self.trial, "text", ""):
            (self.run_dir / "trial.toml").write_text(self.trial.text, encoding="utf-8")
        if self._rrd:
            rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
            rec.save(str(self.run_dir / "trial.rrd"))
            rec.send_blueprint(blueprint())
            from vision.rerun_log import log_hand_frame

            log_hand_frame(rec)
            if self.calib is not None:
                for name, view in self.calib.views.items():  # where each mirror view lies in the frame
                    x, y, w, h = view.region
                    rec.log(
                        f"camera/views/{name}/region",
                        rr.Boxes2D(array=[x, y, w, h], array_format=rr.Box2DFormat.XYWH, labels=[name]),
                        static=True,
                    )
            if self.calib is not None:
                from vision.rerun_log import ReconstructionLogger

                self._frame_logger = ReconstructionLogger(rec, self.calib, image_every=self.image_every)
            self.rec = rec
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
        self._drain()
        if summary:
            self.extra.update(summary)
        for f in self._files.values():
            f.close()
        if self.rec is not None:
            self.rec.flush(timeout_sec=10.0)
            self.rec.disconnect()
        self.write_summary(complete=True)

    # -- producers (any thread, never block) --------------------------------------------------------
    def sample(
        self, cycle: int, t_s: float, state: RunnerState, sp: np.ndarray, p: np.ndarray, out: np.ndarray
    ) -> None:
        self._samples.append((cycle, t_s, state, sp, p, out))

    def event(self, t_s: float, kind: str, name: str, detail: str = "") -> None:
        if kind not in EVENT_KINDS:
            raise ValueError(f"event kind {kind!r} is not one of {', '.join(EVENT_KINDS)}")
        if kind == "fault":
            self.faults.append({"time_s": round(t_s, 6), "reason": detail or name})
        self._events.append((t_s, kind, name, detail))

    def frame(self, record: FrameRecord) -> None:
        self._frames.append(record)

    # -- the writer thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            self._drain()

    def _drain(self) -> None:
        with self._lock:
            samples = _pop_all(self._samples)
            events = _pop_all(self._events)
            frames = _pop_all(self._frames)
            if not (samples or events or frames):
                return
            self._write_samples(samples)
            self._write_events(events)
            for record in frames:
                self._write_frame(record)
            self._flush_files()
            if self.rec is not None:
                # hand the batch to rerun's file sink now (non-blocking), so a crash loses one interval
                self.rec.flush(timeout_sec=0.0)
            self.counts.flushes += 1

    def _flush_files(self) -> None:
        for k, buf in self._buffers.items():
            text = buf.getvalue()
            if text:
                view = memoryview(text.encode("utf-8"))
                while view:
                    view = view[self._files[k].write(view) :]
                buf.seek(0)
                buf.truncate()

    def _write_samples(self, samples: list) -> None:
        if not samples:
            return
        w = self._writers["samples"]
        for cycle, t_s, state, sp, p, out in samples:
            row: list[Any] = [cycle, f"{t_s:.6f}", state.value]
            for i in range(len(CHANNELS)):
                row += [_cell(sp[i], 3), _cell(p[i], 3), _cell(out[i], 3)]
            w.writerow(row)
        self.counts.samples += len(samples)
        if self.rec is None:
            return
        t = np.array([s[1] for s in samples])
        cycles = np.array([s[0] for s in samples], dtype=np.int64)
        codes = np.array([STATE_CODES[s[2]] for s in samples], dtype=float)
        for key, k in (("setpoint_kpa", 3), ("pressure_kpa", 4), ("output_kpa", 5)):
            values = np.array([s[k] for s in samples], dtype=float)
            for i, c in enumerate(CHANNELS):
                col = values[:, i]
                ok = np.isfinite(col)
                if not ok.any():
                    continue
                self.rec.send_columns(
                    f"rig/{key}/{c}",
                    indexes=[
                        rr.TimeColumn("time", duration=t[ok]),
                        rr.TimeColumn("cycle", sequence=cycles[ok]),
                    ],
                    columns=rr.Scalars.columns(scalars=col[ok]),
                )
        self.rec.send_columns(
            "runner/state_code",
            indexes=[rr.TimeColumn("time", duration=t), rr.TimeColumn("cycle", sequence=cycles)],
            columns=rr.Scalars.columns(scalars=codes),
        )

    def _write_events(self, events: list) -> None:
        w = self._writers["events"]
        for t_s, kind, name, detail in events:
            w.writerow([f"{t_s:.6f}", kind, name, detail])
            if self.rec is not None:
                self.rec.reset_time()
                self.rec.set_time("time", duration=max(float(t_s), 0.0))
                entity = {"state": "runner/state", "fault": "runner/faults"}.get(kind, "runner/steps")
                level = {"fault": "ERROR", "state": "INFO", "mark": "INFO"}.get(kind, "DEBUG")
                text = f"{kind} {name}" + (f": {detail}" if detail else "")
                self.rec.log(entity, rr.TextLog(text, level=level))
        self.counts.events += len(events)

    def _write_frame(self, r: FrameRecord) -> None:
        rec = r.reconstruction
        ok = bool(rec is not None and rec.ok)
        failure = r.failure or ("" if rec is None else rec.failure)
        if rec is None and not failure:
            failure = "not reconstructed"
        row: list[Any] = [r.frame, _cell(r.time_s, 6), int(ok), failure]
        for i in range(len(CHANNELS)):
            row += [_cell(r.pressures_kpa[i], 3), _cell(r.setpoints_kpa[i], 3)]
        for f in FINGERS:
            fr = rec.fingers.get(f) if rec is not None else None
            if fr is not None and fr.ok:
                tip = fr.tip_mm
                row += [
                    _cell(math.degrees(fr.theta)),
                    _cell(math.degrees(fr.phi)),
                    _cell(tip[0], 3),
                    _cell(tip[1], 3),
                    _cell(tip[2], 3),
                    1,
                ]
            else:
                row += ["", "", "", "", "", 0]
        for j in range(len(PALM)):
            if rec is not None and bool(rec.palm_ok[j]):
                row.append(_cell(math.degrees(float(rec.config.palm[j]))))
            else:
                row.append("")
        self._writers["frames"].writerow(row)
        self.counts.frames += 1
        self.counts.reconstructed += int(ok)
        if self.rec is not None and rec is not None and self._frame_logger is not None:
            self.rec.reset_time()
            self._frame_logger.log(r.frame, r.time_s, r.image, rec)
            self._log_views(rec)
            for f in FINGERS:
                fr = rec.fingers.get(f)
                if fr is not None and fr.ok and math.isfinite(fr.residual_mm):
                    self.rec.log(f"vision/residual_mm/{f}", rr.Scalars(float(fr.residual_mm)))
            if math.isfinite(r.latency_ms):
                self.rec.log("vision/latency_ms", rr.Scalars(float(r.latency_ms)))
        elif self.rec is not None:
            self.rec.reset_time()
            self.rec.set_time("frame", sequence=r.frame)
            self.rec.set_time("time", duration=max(r.time_s, 0.0) if math.isfinite(r.time_s) else 0.0)
            self.rec.log("vision/ok", rr.Scalars(0.0))
            if failure:
                self.rec.log("vision/failure", rr.TextLog(failure, level="WARN"))

    def _log_views(self, rec: Any) -> None:
        """Detections per view: each view's tips (composite pixels) under ``camera/views/{view}/tips``."""
        det = rec.detections
        if det is None or self.rec is None:
            return
        for name, vd in det.views.items():
            view = self.calib.views.get(name)
            if view is None:
                continue
            pts = [view.to_composite(t.uv) for t in vd.tips]
            if pts:
                self.rec.log(f"camera/views/{name}/tips", rr.Points2D(np.array(pts), radii=4.0))
            else:
                self.rec.log(f"camera/views/{name}/tips", rr.Clear(recursive=False))

    # -- summary -------------------------------------------------------------------------------------
    def write_summary(self, complete: bool) -> None:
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


def _pop_all(d: collections.deque) -> list:
    out = []
    while True:
        try:
            out.append(d.popleft())
        except IndexError:
            return out
