"""The frames a run's online reconstruction dropped, reconstructed afterwards from the run's stored stream.

Online, a frame that arrives while the reconstruction is busy is dropped (frames.csv ``failure`` begins with
"dropped"); the camera folder still holds its bytes, its arrival and its exposure (hal.raw_stream). After a
trial the machine is free, and a job that needs every frame the camera took (``softhand identify``: its fit
wants frames, not whatever a loaded machine kept) reconstructs those afterwards, with the worker's
reconstructor (:func:`batch.work.worker_state`) and the pressures at each frame's arrival (samples.csv) as
``softhand reconstruct`` does. The run's own frames.csv is never touched: the result is another table, the
same columns, the online rows as they were and each dropped frame's row replaced.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from batch.errors import BatchError
from batch.frames import stored_frame
from batch.inputs import describe
from batch.work import pair_pressures, read_samples_table, worker_state, write_atomic
from hal.raw_stream import RawStream, RawStreamError, has_raw_stream
from kinematics.names import frame_columns
from vision.frame_record import frame_row, frames_table

#: the failure text that marks a frame the online reconstruction did not attempt
DROPPED = "dropped"


@dataclass(frozen=True)
class Filled:
    """What :func:`fill_dropped` did: rows in the table, frames dropped online, of those reconstructed now
    (a pose or not: a frame whose stored bytes do not decode keeps its online row) and reconstructed with a
    pose, and the table written."""

    frames: int
    dropped: int
    reconstructed: int
    with_pose: int
    path: Path


def fill_dropped(
    run_dir: str | Path, out: str | Path, progress: Callable[[int, int], None] | None = None
) -> Filled:
    """Write ``out``: ``run_dir``'s frames.csv with every dropped frame that the camera folder holds
    reconstructed (its calibration: ``camera/calib.toml``). ``progress(done, total)`` after each frame.
    Raises :class:`BatchError` when the run has no frames.csv of this version or no stored stream."""
    run_dir, out = Path(run_dir), Path(out)
    header, rows = _read_rows(run_dir / "frames.csv")
    if not has_raw_stream(run_dir):  # a camera that is not Motion JPEG: its frames were never kept
        raise BatchError(f"{run_dir}: no stored camera stream (camera/index.csv); nothing to reconstruct")
    item = describe(run_dir, None, "run")  # a run folder with a stream: its stream, calibration, samples
    try:
        stream = RawStream(item.stream)
    except RawStreamError as exc:
        raise BatchError(str(exc)) from None
    position = {int(f): i for i, f in enumerate(stream.frames)}
    todo = [k for k, r in enumerate(rows) if _dropped(r) and _frame(r) in position]
    _, recon, problem, _ = worker_state(item.calib, None)
    if recon is None:
        raise BatchError(f"{run_dir}: cannot reconstruct the dropped frames: {problem}")
    samples = read_samples_table(item.samples)
    dropped = sum(_dropped(r) for r in rows)
    done = posed = 0
    for n, k in enumerate(todo, start=1):
        f = stored_frame(stream[position[_frame(rows[k])]])
        if f.image is not None:  # a corrupt frame keeps its online row
            record = recon.reconstruct(f.image, f.frame)
            # an index written before it kept exposures: the online row's, where it has one
            record.time_s, record.exposure_s = f.time_s, _seconds(f.exposure_s, rows[k].get("exposure_s"))
            pair_pressures(record, samples)
            rows[k] = dict(zip(header, (str(v) for v in frame_row(record)), strict=True))
            done += 1
            posed += int(record.ok)
        if progress is not None:
            progress(n, len(todo))
    _write_rows(out, header, rows)
    return Filled(len(rows), dropped, done, posed, out)


def _frame(row: dict[str, str]) -> int | None:
    """The row's frame number, or None where the cell is not one (a damaged table: that row is left as it is)."""
    try:
        return int(row.get("frame") or "")
    except ValueError:
        return None


def _seconds(stored: float, online: str | None) -> float:
    """The stream's exposure, else the online row's (NaN where neither has one or the cell is damaged)."""
    if math.isfinite(stored) or not online:
        return stored
    try:
        return float(online)
    except ValueError:
        return math.nan


def _dropped(row: dict[str, str]) -> bool:
    return row.get("ok") != "1" and (row.get("failure") or "").startswith(DROPPED)


def _read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header, rows = list(reader.fieldnames or []), list(reader)
    except OSError as exc:
        raise BatchError(f"{path}: cannot read the run's frames ({exc.strerror})") from None
    except (csv.Error, UnicodeDecodeError) as exc:
        raise BatchError(
            f"{path}: not a readable frames table ({exc}); run softhand analyze RUN to see where"
        ) from None
    if header != frame_columns():
        raise BatchError(
            f"{path}: its columns are not those of this softhand's frames.csv (an older run folder?); "
            "reconstruct the whole run again instead (softhand reconstruct RUN)"
        )
    return header, rows


def _write_rows(path: Path, header: list[str], rows: list[dict[str, str]]) -> None:
    buf = io.StringIO(newline="")
    frames_table(buf).writerows([r[c] for c in header] for r in rows)
    write_atomic(path, buf.getvalue())


__all__ = ["DROPPED", "Filled", "fill_dropped"]
