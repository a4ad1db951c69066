"""What a batch input is: a run folder (its stored camera stream), a video file or a folder of images.

Each input gets a short unique ``key`` (its folder name in the output), a kind, its frame count, the
calibration it is reconstructed with (``--calib``, else a run folder's own ``camera/calib.toml``), and for a
run folder its ``samples.csv`` (to pair each frame with the pressures at its arrival, as online).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2

from batch.errors import BatchError
from hal.camera import IMAGE_SUFFIXES, raw_stream_folder
from hal.raw_stream import CALIB, RawStream


@dataclass(frozen=True)
class BatchInput:
    """One input. ``kind``: "run" (a run folder's stored stream), "video" or "images". ``frames``: how many.
    ``calib``: the calibration file, or None when there is none (its rows then say so). ``stream``: the raw
    stream folder (runs); ``files``: the images, in name order (folders)."""

    key: str
    path: Path
    kind: str
    frames: int
    calib: Path | None
    stream: Path | None = None
    samples: Path | None = None
    files: tuple[str, ...] = ()
    problem: str = ""  # why some of its frames cannot be read (a stream cut off by a crash)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "input"


def _video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not cap.isOpened():
            raise BatchError(f"{path}: OpenCV cannot open this video (unsupported codec or not a video)")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()
    if n <= 0:
        raise BatchError(
            f"{path}: the video does not say how many frames it has; convert it to an image folder"
        )
    return n


def describe(path: Path, calib: Path | None, key: str) -> BatchInput:
    """The :class:`BatchInput` of ``path``; :class:`BatchError` if it is none of the three kinds."""
    if not path.exists():
        raise BatchError(f"{path}: no such video file or folder (nor a run folder)")
    if path.is_dir():
        folder = raw_stream_folder(path)
        if folder is not None:
            stream = RawStream(folder)
            own = folder / CALIB
            run = folder.parent if folder.name == "camera" else folder
            samples = run / "samples.csv"
            return BatchInput(
                key,
                path,
                "run",
                len(stream),
                calib or (own if own.is_file() else None),
                folder,
                samples if samples.is_file() else None,
                problem="; ".join(stream.problems[:3]) + (" …" if len(stream.problems) > 3 else ""),
            )
        files = tuple(sorted(p.name for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES))
        if not files:
            raise BatchError(
                f"{path}: neither a run folder with a stored camera stream (camera/index.csv) nor a folder of "
                f"images ({', '.join(IMAGE_SUFFIXES)})"
            )
        return BatchInput(key, path, "images", len(files), calib, files=files)
    return BatchInput(key, path, "video", _video_frames(path), calib)


def resolve_inputs(paths: list[Path], calib: Path | None) -> list[BatchInput]:
    """Every input described, with keys unique in the output (the folder or file name, made unique)."""
    seen: dict[str, int] = {}
    out = []
    for path in paths:
        base = _slug(path.resolve().name)
        seen[base] = seen.get(base, 0) + 1
        key = base if seen[base] == 1 else f"{base}-{seen[base]}"
        out.append(describe(path, calib, key))
    return out


__all__ = ["BatchInput", "describe", "resolve_inputs"]
