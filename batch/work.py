"""What a worker does with one chunk: reconstruct its frames and write its rows (and its part of the
recording) to the output, atomically, so a finished chunk is never redone and a half-written one never read.

The calibration, the workspace database and the detector (its ONNX sessions) are loaded once per worker
process and kept (:func:`worker_state`), not once per chunk; a cluster worker pays them once.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from batch.frames import read_chunk
from batch.inputs import BatchInput
from kinematics.names import CHANNELS
from vision.frame_record import FrameRecord, frame_row

#: per worker process: (calib path, detector) → (calibration, reconstructor) and samples.csv → arrays
_STATE: dict[Any, Any] = {}
NO_CALIB = "no calibration: give --calib, or keep camera/calib.toml in the run folder"


@dataclass(frozen=True)
class ChunkTask:
    """One chunk: positions ``start``..``stop - 1`` of ``item``, its output files, how to reconstruct."""

    item: BatchInput
    start: int
    stop: int
    rows_path: Path
    rrd_path: Path | None
    recording_id: str
    detector: str | None = None
    image_every: int = 0
    fps: float = 30.0


@dataclass(frozen=True)
class ChunkResult:
    """What a chunk did: frames, reconstructed, unreadable (corrupt, truncated, no calibration), the worker's
    pid, whether it loaded its state for this chunk, and the seconds it took."""

    key: str
    start: int
    frames: int
    reconstructed: int
    unreadable: int
    pid: int
    loaded: bool
    seconds: float


def worker_state(calib_path: Path | None, detector: str | None) -> tuple[Any, Any, str, bool]:
    """(calibration, reconstructor, problem, loaded now) for this process: the model, the database and its
    mapper once per process, a reconstructor per calibration text and detector (a learned detector's ONNX
    sessions once per detector table). ``loaded`` says whether this call loaded the process's heavy state."""
    if calib_path is None:
        return None, None, NO_CALIB, False
    try:
        text = calib_path.read_bytes()
    except OSError as exc:
        return None, None, f"{calib_path}: cannot read the calibration ({exc.strerror})", False
    key = (hashlib.sha256(text).hexdigest(), detector)
    if key in _STATE:
        calib, recon, problem = _STATE[key]
        return calib, recon, problem, False
    # imported here: the client process needs none of the reconstruction to plan and merge a batch
    from vision.calib import load_calib
    from vision.errors import VisionError
    from vision.learned.select import detector_from_calib
    from vision.reconstruct import Reconstructor
    from vision.store import load_workspace

    loaded = "model" not in _STATE
    if loaded:  # the heavy part, once per process: the database's KD-trees and the compiled kernels
        import cv2

        from kinematics.model import HandModel

        cv2.setNumThreads(1)  # one core per worker: the cluster, not OpenCV, spreads the work
        _STATE["model"] = HandModel()
        _STATE["database"], _, _ = load_workspace(_STATE["model"])
    calib = recon = None
    problem = ""
    try:
        calib = load_calib(calib_path)
        if detector is not None:
            calib = dataclasses.replace(calib, extra={**calib.extra, "detector": {"kind": detector}})
        table = json.dumps(calib.extra.get("detector"), sort_keys=True)
        if ("detector", table) not in _STATE:
            _STATE[("detector", table)] = detector_from_calib(calib)
        recon = Reconstructor(
            calib, _STATE["model"], _STATE["database"], _STATE[("detector", table)], _STATE.get("mapper")
        )
        _STATE["mapper"] = recon.mapper  # the mapper depends on the model and database only: shared
    except VisionError as exc:
        calib, recon, problem = None, None, str(exc)
    _STATE[key] = (calib, recon, problem)
    return calib, recon, problem, loaded


def read_samples_table(path: Path | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """samples.csv's time (n,) s, setpoints and pressures (n, 9) kPa, once per worker; None without it."""
    if path is None:
        return None
    if str(path) in _STATE:
        return _STATE[str(path)]
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r.get(name) else math.nan for r in rows])

    t = col("time_s")
    sp = np.column_stack([col(f"{c}_setpoint_kpa") for c in CHANNELS]) if rows else np.zeros((0, 9))
    p = np.column_stack([col(f"{c}_pressure_kpa") for c in CHANNELS]) if rows else np.zeros((0, 9))
    _STATE[str(path)] = (t, sp, p)
    return _STATE[str(path)]


def pair_pressures(record: FrameRecord, samples: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> None:
    """The setpoints and pressures at the frame's time, interpolated between cycles as online."""
    if samples is None or not math.isfinite(record.time_s) or len(samples[0]) == 0:
        return
    t, sp, p = samples
    if record.time_s < t[0] or record.time_s > t[-1] + 0.05:
        return
    record.setpoints_kpa = np.array([np.interp(record.time_s, t, sp[:, i]) for i in range(sp.shape[1])])
    record.pressures_kpa = np.array([np.interp(record.time_s, t, p[:, i]) for i in range(p.shape[1])])


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Reconstruct one chunk and write its rows to ``task.rows_path`` (atomically: a temporary file renamed)."""
    t0 = time.perf_counter()
    calib, recon, problem, loaded = worker_state(task.item.calib, task.detector)
    samples = read_samples_table(task.item.samples)
    logger = _chunk_logger(task, calib) if recon is not None and task.rrd_path is not None else None
    buf = io.StringIO()
    rows = csv.writer(buf, lineterminator="\n")
    n = n_ok = bad = 0
    first: int | None = None  # the position of the chunk's first unreadable frame
    for k, f in enumerate(read_chunk(task.item, task.start, task.stop, task.fps)):
        if recon is None or f.image is None:
            record = FrameRecord.failed(f.frame, f.problem or problem)
            bad += 1
            first = task.start + k if first is None else first
        else:
            record = recon.reconstruct(f.image, f.frame)
        record.time_s = f.time_s
        record.exposure_s = f.exposure_s
        record.source = f.source
        pair_pressures(record, samples)
        rows.writerow(frame_row(record))
        if logger is not None:
            # a stored stream's frame as the camera sent it (no second JPEG encoding: ~12 ms a frame, and
            # the recording then shows the very bytes that were reconstructed); a corrupt one not at all
            logger.log(record, f.jpeg if f.jpeg is not None and f.image is not None else f.image)
        n += 1
        n_ok += int(record.ok)
    expected = min(task.stop, task.item.frames) - task.start
    for i in range(n, expected):  # positions the source could not deliver at all (a stream cut short)
        record = FrameRecord.failed(task.start + i, task.item.problem or "truncated input: frame not found")
        rows.writerow(frame_row(record))
        bad += 1
        first = task.start + i if first is None else first
    if logger is not None:
        _close_logger(logger, task.rrd_path)
    counts = {"frames": max(n, expected), "reconstructed": n_ok, "unreadable": bad, "first_unreadable": first}
    write_atomic(task.rows_path.with_suffix(".json"), json.dumps(counts) + "\n")
    write_atomic(task.rows_path, buf.getvalue())  # last: its presence says the chunk is finished
    return ChunkResult(
        task.item.key, task.start, counts["frames"], n_ok, bad, os.getpid(), loaded, time.perf_counter() - t0
    )


def _chunk_logger(task: ChunkTask, calib: Any) -> Any:
    from vision.rerun_log import FrameLogger, open_recording  # rerun only where a recording is written

    assert task.rrd_path is not None
    task.rrd_path.parent.mkdir(parents=True, exist_ok=True)
    rec = open_recording(task.rrd_path.with_suffix(".rrd.part"), recording_id=task.recording_id, calib=calib)
    return FrameLogger(rec, calib, image_every=task.image_every)


def _close_logger(logger: Any, path: Path | None) -> None:
    logger.rec.flush(timeout_sec=30.0)
    logger.rec.disconnect()
    assert path is not None
    os.replace(path.with_suffix(".rrd.part"), path)


def write_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` whole or not at all: a temporary file, synced, renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".part")
    with tmp.open("w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


__all__ = [
    "NO_CALIB",
    "ChunkResult",
    "ChunkTask",
    "pair_pressures",
    "read_samples_table",
    "run_chunk",
    "worker_state",
    "write_atomic",
]
