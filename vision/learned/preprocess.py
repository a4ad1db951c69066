"""Pre-processing of view crops for the learned models, and the coordinate maps between a view and a model.

Training (:mod:`training`) and the runtime (:mod:`vision.learned.detector`) both call these
functions, so what a model sees at run time is what it was trained on.

A model input is a batch ``(N, 3, S, S)`` float32: each view cut from the composite frame with its mirror
undone (:meth:`~vision.calib.ViewCalib.crop`, flipped-view pixels), resized to ``S × S`` with area
averaging, channels RGB, scaled to 0..1. Views are not square (424×420, 424×520 on the simulated rig),
so the two axes scale independently; every map here keeps them apart.

Coordinates: pixel centres sit at integers. A view of width ``w`` and a grid of ``G`` cells across are
related through the normalised coordinate ``t = (x + 0.5) / w``: grid coordinate ``q = t · G − 0.5``.
"""

from __future__ import annotations

import cv2
import numpy as np

from vision.calib import Calibration


def resize_view(crop: np.ndarray, size: int) -> np.ndarray:
    """One view crop (h, w, 3) uint8 BGR → (size, size, 3) uint8 BGR, area-averaged."""
    return cv2.resize(np.ascontiguousarray(crop), (size, size), interpolation=cv2.INTER_AREA)


def to_input(small: np.ndarray) -> np.ndarray:
    """Resized crops (..., S, S, 3) uint8 BGR → model input (..., 3, S, S) float32 RGB in 0..1."""
    rgb = small[..., ::-1]
    chw = np.moveaxis(rgb, -1, -3)
    return np.ascontiguousarray(chw, dtype=np.float32) * np.float32(1.0 / 255.0)


def frame_batch(frame: np.ndarray, calib: Calibration, size: int) -> tuple[list[str], np.ndarray]:
    """Every view of a composite frame (H, W, 3) uint8 BGR as one batch (n_views, 3, size, size) float32.

    The same values as :func:`to_input` of :func:`resize_view` of each view's crop, made faster: each view
    region is area-resized where it lies in the frame (no copy of the flipped crop) and the mirror is undone
    on the small image (area averaging commutes with a flip), then all views are converted in one step.
    """
    names = list(calib.views)
    small = np.empty((len(names), size, size, 3), np.uint8)
    for k, name in enumerate(names):
        view = calib.views[name]
        x, y, w, h = view.region
        s = cv2.resize(frame[y : y + h, x : x + w], (size, size), interpolation=cv2.INTER_AREA)
        code = _FLIP_CODES.get(view.flip)
        if code is None:
            small[k] = s
        else:
            cv2.flip(s, code, dst=small[k])
    return names, to_input(small)


#: cv2.flip codes of the calibration's mirror flips (none: no flip)
_FLIP_CODES = {"horizontal": 1, "vertical": 0, "both": -1}


def view_to_grid(xy: np.ndarray, view_wh: tuple[int, int], grid_wh: tuple[int, int]) -> np.ndarray:
    """View pixels (..., 2) → continuous grid coordinates (..., 2) of a (gw, gh) grid."""
    xy = np.asarray(xy, float)
    w, h = view_wh
    gw, gh = grid_wh
    return np.stack([(xy[..., 0] + 0.5) / w * gw - 0.5, (xy[..., 1] + 0.5) / h * gh - 0.5], axis=-1)


def grid_to_view(q: np.ndarray, view_wh: tuple[int, int], grid_wh: tuple[int, int]) -> np.ndarray:
    """Continuous grid coordinates (..., 2) → view pixels (..., 2): the inverse of :func:`view_to_grid`."""
    q = np.asarray(q, float)
    w, h = view_wh
    gw, gh = grid_wh
    return np.stack([(q[..., 0] + 0.5) / gw * w - 0.5, (q[..., 1] + 0.5) / gh * h - 0.5], axis=-1)


def sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # overflow-free
