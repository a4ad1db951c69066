"""A run folder's stored camera stream made by the simulated camera, without a trial: frames of random
reachable poses rendered, JPEG-encoded as the simulated camera does, and written by hal.raw_stream's writer
(for the batch re-processing's tests and benchmark). Returns the poses, the ground truth."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from hal.raw_stream import FOLDER, RawStreamWriter
from kinematics.model import HandConfig, HandModel
from sim.render import Renderer
from vision.calib import Calibration, default_calib_path, load_calib


def write_raw_run(
    run_dir: str | Path,
    frames: int,
    seed: int = 0,
    calib_path: Path | None = None,
    fps: float = 30.0,
    quality: int = 90,
    exposure_lag_s: float | None = None,
) -> list[HandConfig]:
    """``run_dir/camera/`` with ``frames`` rendered frames at ``fps`` (frame k arriving at k / fps s; with
    ``exposure_lag_s`` each exposed that long before its arrival, else not stamped); the calibration copied
    beside them."""
    calib_path = calib_path or default_calib_path()
    calib: Calibration = load_calib(calib_path)
    model = HandModel()
    renderer = Renderer(calib, model, seed=seed)
    rng = np.random.default_rng(seed)
    writer = RawStreamWriter(Path(run_dir) / FOLDER, calib_path.read_text(encoding="utf-8"))
    poses = []
    try:
        for k in range(frames):
            config = model.random_config(rng, margin=0.15)
            image = renderer.render(config, frame_index=k).image
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            assert ok
            lag = math.nan if exposure_lag_s is None else exposure_lag_s
            writer.write(k, k / fps, buf.tobytes(), k / fps - lag)
            poses.append(config)
    finally:
        writer.close()
    return poses


__all__ = ["write_raw_run"]
