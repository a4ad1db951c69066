"""The frames of one chunk of an input, read by position: a seek, never a decode from the start.

A run folder's stream is read at the chunk's first byte offset; a video is positioned with OpenCV's
``CAP_PROP_POS_FRAMES`` (exact for intra-only codecs such as Motion JPEG; FFmpeg decodes from the nearest
keyframe before it otherwise); an image folder is a slice of its sorted names.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from batch.errors import BatchError
from batch.inputs import BatchInput
from hal.raw_stream import RawFrame, RawStream


@dataclass(frozen=True)
class ChunkFrame:
    """One frame: its number (the stream's counter, or the position), its time (s; NaN unknown), the image
    (H, W, 3) uint8 BGR or None with ``problem`` saying why, its stored JPEG bytes (runs) or None, and its
    exposure (s on the time's clock; runs whose camera stamped it, NaN elsewhere)."""

    frame: int
    time_s: float
    image: np.ndarray | None
    problem: str = ""
    jpeg: bytes | None = None
    source: str = ""  # the image file, for a folder of images
    exposure_s: float = math.nan


def read_chunk(item: BatchInput, start: int, stop: int, fps: float) -> Iterator[ChunkFrame]:
    """The frames at positions ``start``..``stop - 1`` of ``item``; times from the stream, else index / fps."""
    if item.kind == "run":
        assert item.stream is not None
        for raw in RawStream(item.stream).range(start, stop):
            yield stored_frame(raw)
    elif item.kind == "images":
        for i in range(start, min(stop, len(item.files))):
            name = item.files[i]
            image = cv2.imread(str(item.path / name), cv2.IMREAD_COLOR)
            why = "" if image is not None else f"{name}: not a readable image (truncated or corrupt?)"
            yield ChunkFrame(i, i / fps, image, why, source=name)
    else:
        yield from _video_chunk(item, start, stop, fps)


def stored_frame(raw: RawFrame) -> ChunkFrame:
    """A run's stored frame decoded: its image, or None with the problem when its bytes do not decode."""
    image = cv2.imdecode(np.frombuffer(raw.jpeg, np.uint8), cv2.IMREAD_COLOR)
    why = "" if image is not None else "corrupt frame: its stored JPEG bytes do not decode"
    return ChunkFrame(raw.frame, raw.time_s, image, why, raw.jpeg, exposure_s=raw.exposure_s)


def _video_chunk(item: BatchInput, start: int, stop: int, fps: float) -> Iterator[ChunkFrame]:
    cap = cv2.VideoCapture(str(item.path), cv2.CAP_FFMPEG)
    try:
        if start:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
        video_fps = float(cap.get(cv2.CAP_PROP_FPS)) or fps
        for i in range(start, stop):
            ok, image = cap.read()
            if not ok:  # a stream cut short: the rest of the chunk's rows say so
                yield ChunkFrame(i, i / video_fps, None, "truncated video: no frame at this position")
                continue
            yield ChunkFrame(i, i / video_fps, image)
    finally:
        cap.release()


def _first_size(item: BatchInput) -> tuple[int, int] | None:
    """(width, height) of an input's first frame, or None if it cannot be read (its row will say why)."""
    for f in read_chunk(item, 0, 1, 30.0):
        return None if f.image is None else (f.image.shape[1], f.image.shape[0])
    return None


def check_sizes(inputs: list[BatchInput]) -> None:
    """Refuse, before any work, an input whose frames are not the size its calibration is for: every image
    of a folder (by its header) and a video (by its stream) through hal.camera's guard, a run's stream by its
    first frame. :class:`BatchError` names the first misfit and both sizes."""
    from hal.camera import CameraError, check_frame_size, open_source
    from vision.calib import load_calib  # the client needs only the [image] size
    from vision.errors import VisionError

    for item in inputs:
        if item.calib is None or item.frames == 0:
            continue
        try:
            calib = load_calib(item.calib)
        except VisionError:
            continue  # the chunks' rows will carry the calibration's error
        if item.kind in ("images", "video"):
            source = open_source(item.path)
            try:
                check_frame_size(source, calib.width, calib.height, str(item.calib))
            except CameraError as exc:
                raise BatchError(str(exc)) from None
            finally:
                source.close()
            continue
        size = _first_size(item)
        if size is not None and size != (calib.width, calib.height):
            raise BatchError(
                f"{item.path}: its frames are {size[0]}×{size[1]} but {item.calib} is for "
                f"{calib.width}×{calib.height}; give the calibration of the camera that filmed it"
            )


__all__ = ["ChunkFrame", "check_sizes", "read_chunk", "stored_frame"]
