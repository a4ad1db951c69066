"""The camera stream as it arrived: every frame's JPEG bytes, not re-encoded, with its index and arrival time.

A run folder keeps it in ``camera/`` (docs/run-folder.md, "camera/"):

- ``stream.mjpeg``: the JPEG images one after another, exactly the bytes the camera sent (a *Motion JPEG*
  elementary stream: ``ffplay -f mjpeg stream.mjpeg``, VLC, or OpenCV's FFmpeg backend open it);
- ``index.csv``: one row per frame, ``frame`` (the camera's frame counter from 0), ``time_s`` (arrival, seconds
  since the trial's start on the controller's clock), ``offset`` and ``size`` (bytes in stream.mjpeg), and
  ``exposure_s`` (the exposure on the same clock where the camera stamped the frame, empty elsewhere; an
  index written before the column existed has four columns and still reads);
- ``calib.toml``: the calibration the trial ran with, so the folder can be reconstructed again alone.

Every frame is kept, those the online reconstruction dropped because it was busy included. The files are
only appended to and flushed with the recorder's other tables, so a crash loses the last moments at most:
:class:`RawStream` reads a folder cut off mid-write, keeping every frame whose bytes are whole and saying how
many it left out. Reading a frame is a seek to its offset, never a decode of the frames before it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hal.errors import HalError

FOLDER = "camera"
STREAM = "stream.mjpeg"
INDEX = "index.csv"
CALIB = "calib.toml"
COLUMNS = ("frame", "time_s", "offset", "size", "exposure_s")
#: the index of a folder written before exposures were kept: read the same, every exposure unknown
COLUMNS_V1 = COLUMNS[:4]
#: a frame number must fit the index's 64-bit arrays (a counter from 0 never comes near)
MAX_FRAME = 2**62
#: JPEG's start-of-image and end-of-image markers: a frame's bytes must begin and end with them
SOI, EOI = b"\xff\xd8", b"\xff\xd9"


class RawStreamError(HalError):
    """A raw camera stream that cannot be read at all; the message names the file and what to do."""


class RawStreamWriter:
    """Appends frames to ``folder/stream.mjpeg`` and ``folder/index.csv`` (the folder is made). Not
    thread-safe: one writer thread. ``calib_text`` is written once as ``calib.toml``."""

    def __init__(self, folder: str | Path, calib_text: str | None = None) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        if calib_text is not None:
            (self.folder / CALIB).write_text(calib_text, encoding="utf-8")
        self._stream = (self.folder / STREAM).open("wb")
        self._index = (self.folder / INDEX).open("w", newline="", encoding="utf-8")
        self._rows = csv.writer(self._index, lineterminator="\n")
        self._rows.writerow(COLUMNS)
        self._offset = 0
        self.frames = 0

    def write(self, frame: int, time_s: float, jpeg: bytes, exposure_s: float = math.nan) -> None:
        """One frame: its counter, its arrival time and exposure (s since the trial's start; NaN unknown) and
        its JPEG bytes."""
        self._stream.write(jpeg)
        self._rows.writerow((frame, _seconds(time_s), self._offset, len(jpeg), _seconds(exposure_s)))
        self._offset += len(jpeg)
        self.frames += 1

    def flush(self) -> None:
        """The stream before its index, so every indexed frame's bytes are on disk."""
        self._stream.flush()
        self._index.flush()

    def close(self) -> None:
        if not self._stream.closed:
            self.flush()
            self._stream.close()
            self._index.close()


def _seconds(t: float) -> str:
    return f"{t:.6f}" if math.isfinite(t) else ""


@dataclass(frozen=True)
class RawFrame:
    """One stored frame: counter, arrival time (s, NaN if unknown), its JPEG bytes and its exposure (s on the
    arrival's clock, NaN where the camera did not stamp it)."""

    frame: int
    time_s: float
    jpeg: bytes
    exposure_s: float = math.nan


class RawStream:
    """A stored stream, read by position: ``len(stream)`` frames, ``stream[i]`` the i-th (0-based, in arrival
    order), :meth:`range` a slice. ``skipped`` counts index rows left out (cut off by a crash, or pointing
    past the end of stream.mjpeg); ``problems`` says which."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.stream_path = self.folder / STREAM
        index_path = self.folder / INDEX
        for path in (self.stream_path, index_path):
            if not path.is_file():
                raise RawStreamError(f"{path}: missing; this folder holds no raw camera stream")
        size = self.stream_path.stat().st_size
        frames, times, offsets, sizes, exposures, self.problems = _read_index(index_path, size)
        self.frames = np.asarray(frames, dtype=np.int64)
        self.times_s = np.asarray(times, dtype=float)
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.sizes = np.asarray(sizes, dtype=np.int64)
        self.exposures_s = np.asarray(exposures, dtype=float)
        self.skipped = len(self.problems)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> RawFrame:
        return next(iter(self.range(i, i + 1)))

    def range(self, start: int, stop: int):
        """The frames at positions ``start``..``stop - 1``, read with one seek (an iterator of RawFrame)."""
        stop = min(stop, len(self))
        if start >= stop:
            return
        with self.stream_path.open("rb") as fh:
            fh.seek(int(self.offsets[start]))
            for i in range(start, stop):
                if fh.tell() != self.offsets[i]:
                    fh.seek(int(self.offsets[i]))
                data = fh.read(int(self.sizes[i]))
                yield RawFrame(int(self.frames[i]), float(self.times_s[i]), data, float(self.exposures_s[i]))


def _read_index(path: Path, stream_size: int) -> tuple[list, list, list, list, list, list[str]]:
    """The index's columns, keeping only rows whose bytes lie whole inside the stream file."""
    frames: list[int] = []
    times: list[float] = []
    offsets: list[int] = []
    sizes: list[int] = []
    exposures: list[float] = []
    problems: list[str] = []
    text = path.read_text(encoding="utf-8", errors="replace")
    # plain comma-separated numbers, never quoted (RawStreamWriter): split by hand, so that no line, however
    # mangled (a field of megabytes, a stray quote), stops the reading of the lines after it
    lines = text.split("\n")
    header = lines[0].strip("\r").split(",")
    if tuple(header) not in (COLUMNS, COLUMNS_V1):
        raise RawStreamError(
            f"{path}: not a raw-stream index (its header should be {','.join(COLUMNS)}); this camera folder "
            "cannot be reconstructed again"
        )
    complete = text.endswith("\n")
    width = len(header)
    rows = [line.strip("\r").split(",") for line in (lines[1:-1] if complete else lines[1:])]
    for n, row in enumerate(rows, start=2):
        cut = n == len(rows) + 1 and not complete
        try:
            if len(row) != width or cut:  # a row cut mid-write may still parse, to a wrong size
                raise ValueError
            frame, t, offset, size = (int(row[0]), _float(row[1]), int(row[2]), int(row[3]))
            exposure = _float(row[4]) if width > 4 else math.nan
        except ValueError:
            problems.append(f"{path}:{n}: {'cut off' if cut else 'unreadable row'}")
            continue
        if not 0 <= frame < MAX_FRAME:
            problems.append(f"{path}:{n}: frame number {row[0][:20]} out of range")
            continue
        if offset < 0 or size <= 0 or offset + size > stream_size:
            problems.append(f"{path}:{n}: frame {frame} lies past the end of {STREAM} (cut off)")
            continue
        frames.append(frame)
        times.append(t)
        offsets.append(offset)
        sizes.append(size)
        exposures.append(exposure)
    return frames, times, offsets, sizes, exposures, problems


def _float(text: str) -> float:
    return float(text) if text else math.nan


def has_raw_stream(run_dir: str | Path) -> bool:
    """Whether a run folder keeps its camera stream (``camera/index.csv``)."""
    return (Path(run_dir) / FOLDER / INDEX).is_file()


__all__ = ["CALIB", "FOLDER", "INDEX", "STREAM", "RawFrame", "RawStream", "RawStreamError", "RawStreamWriter"]
