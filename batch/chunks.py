"""Cutting inputs into chunks, where each chunk's files live, and merging finished chunks in frame order.

A chunk is ``chunk_frames`` consecutive positions of one input. Its rows go to
``<input>/chunks/<start>-<stop>.csv`` (and its part of the recording beside, ``.rrd``), written whole or not at
all, so a chunk whose rows exist is finished: a batch started again redoes only the others. The merge writes
``frames.csv`` (the header, then every chunk's rows in position order: byte for byte what a serial run
writes) and ``trial.rrd`` (the chunks' recordings merged by rerun's own ``rerun rrd merge``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

from batch.errors import BatchError
from batch.inputs import BatchInput
from batch.work import ChunkTask
from kinematics.names import frame_columns


def item_dir(out: Path, item: BatchInput, single: bool) -> Path:
    """Where an input's results go: the output folder itself for one input, ``out/<key>`` for several."""
    return out if single else out / item.key


def plan(
    inputs: list[BatchInput],
    out: Path,
    chunk_frames: int,
    *,
    detector: str | None = None,
    image_every: int = 0,
    fps: float = 30.0,
    rrd: bool = True,
) -> list[ChunkTask]:
    """Every chunk of every input, in input then position order."""
    if chunk_frames < 1:
        raise BatchError(f"--chunk-frames {chunk_frames}: must be at least 1")
    tasks = []
    single = len(inputs) == 1
    for item in inputs:
        folder = item_dir(out, item, single) / "chunks"
        # one recording per input, the same id in every chunk, so rerun merges them into one
        rid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"softhand-batch:{out.resolve()}:{item.key}"))
        for start in range(0, item.frames, chunk_frames):
            stop = min(start + chunk_frames, item.frames)
            name = f"{start:08d}-{stop:08d}"
            tasks.append(
                ChunkTask(
                    item,
                    start,
                    stop,
                    folder / f"{name}.csv",
                    folder / f"{name}.rrd" if rrd else None,
                    rid,
                    detector,
                    image_every,
                    fps,
                )
            )
    return tasks


def finished(task: ChunkTask) -> bool:
    """Whether a chunk is finished: its rows are renamed into place last, after its counts and recording (a
    chunk with no calibration has no recording)."""
    return task.rows_path.is_file() and task.rows_path.with_suffix(".json").is_file()


def merge_rows(tasks: list[ChunkTask], path: Path) -> int:
    """``frames.csv`` from the chunks' rows, in order; returns the row count."""
    tmp = path.with_suffix(".csv.part")
    n = 0
    with tmp.open("w", encoding="utf-8", newline="") as out:
        out.write(",".join(frame_columns()) + "\n")
        for task in sorted(tasks, key=lambda t: t.start):
            text = task.rows_path.read_text(encoding="utf-8")
            n += text.count("\n")
            out.write(text)
    os.replace(tmp, path)
    return n


def _rerun_cli() -> str:
    here = Path(sys.executable).with_name("rerun")
    found = str(here) if here.is_file() else shutil.which("rerun")
    if found is None:
        raise BatchError("the rerun command-line tool is not installed (it ships with rerun-sdk); reinstall")
    return found


def merge_recordings(tasks: list[ChunkTask], path: Path) -> bool:
    """``trial.rrd`` from the chunks' recordings (rerun's ``rrd merge``); False when there are none."""
    parts = [
        str(t.rrd_path) for t in sorted(tasks, key=lambda t: t.start) if t.rrd_path and t.rrd_path.is_file()
    ]
    if not parts:
        return False
    tmp = path.with_suffix(".rrd.part")
    proc = subprocess.run(
        [_rerun_cli(), "rrd", "merge", *parts, "-o", str(tmp)], capture_output=True, text=True, timeout=600
    )
    if proc.returncode != 0:
        raise BatchError(
            f"{path}: rerun could not merge the chunks' recordings: {proc.stderr.strip()[-300:]}"
        )
    os.replace(tmp, path)
    return True


__all__ = ["finished", "item_dir", "merge_recordings", "merge_rows", "plan"]
