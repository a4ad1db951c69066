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

import functools
import math

import cv2
import numpy as np

from vision.calib import Calibration
from vision.kernels import area_batch_kernel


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

    The values of :func:`to_input` of :func:`resize_view` of each view's crop (to a grey level: OpenCV's
    float sums and these differ in the last bit now and then, which can move a rounding), made in one
    compiled pass (:func:`vision.kernels.area_batch_kernel`, OpenCV's INTER_AREA weights): each view
    region is area-resized where it lies in the frame (no copy of the flipped crop), the mirror is undone
    on the small image (area averaging commutes with a flip), and the result is written as RGB in 0..1.
    OpenCV's INTER_AREA takes 1.6 ms per 424×420 view at a non-integer scale; this, 0.3 ms.
    """
    names = list(calib.views)
    regions = np.array([calib.views[n].region for n in names], np.intp).reshape(-1, 4)
    flips = np.array([_FLIPS[calib.views[n].flip] for n in names], np.bool_).reshape(-1, 2)
    x_first, x_weights, y_first, y_weights = _batch_tables(tuple(map(tuple, regions[:, 2:])), size)
    out = np.empty((len(names), 3, size, size), np.float32)
    area_batch_kernel(frame, regions, flips, x_first, x_weights, y_first, y_weights, out)
    return names, out


#: per calibration flip: (mirror the columns, mirror the rows)
_FLIPS = {None: (False, False), "none": (False, False), "horizontal": (True, False)}
_FLIPS |= {"vertical": (False, True), "both": (True, True)}


@functools.lru_cache(maxsize=16)
def _batch_tables(sizes: tuple[tuple[int, int], ...], size: int) -> tuple[np.ndarray, ...]:
    """:func:`area_tables` of every view (w, h) to ``size``, padded to one width K and stacked:
    x_first (V, S), x_weights (V, S, K), y_first, y_weights."""
    xs = [area_tables(w, size) for w, _ in sizes]
    ys = [area_tables(h, size) for _, h in sizes]
    k = max(t[1].shape[1] for t in xs + ys)

    def stack(tabs: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
        weights = np.zeros((len(tabs), size, k), np.float32)
        for v, (_, wt) in enumerate(tabs):
            weights[v, :, : wt.shape[1]] = wt
        return np.stack([f for f, _ in tabs]), weights

    return (*stack(xs), *stack(ys))


def area_tables(src: int, dst: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's INTER_AREA weights for ``src`` pixels down to ``dst`` (``computeResizeAreaTab``): output
    pixel i is ``Σ_j weights[i, j] · in[first[i] + j]``; first (dst,) intp, weights (dst, K) float32,
    zero-padded. The interval [i·s, (i+1)·s) of the source (s = src/dst) in whole and partial pixels,
    each weighed by its overlap over the interval's width."""
    if not 0 < dst <= src:
        raise ValueError(f"area tables shrink: need 0 < dst <= src, got {src} → {dst}")
    scale = 1.0 / (dst / src)  # as cv::resize takes it (1 / inv_scale)
    rows: list[tuple[int, list[float]]] = []
    for i in range(dst):
        f1 = i * scale
        f2 = f1 + scale
        cell = min(scale, src - f1)
        s2 = min(math.floor(f2), src - 1)
        s1 = min(math.ceil(f1), s2)
        first, w = s1, []
        if s1 - f1 > 1e-3:
            first, w = s1 - 1, [(s1 - f1) / cell]
        w += [1.0 / cell] * (s2 - s1)
        if f2 - s2 > 1e-3:
            w.append(min(f2 - s2, 1.0, cell) / cell)
        rows.append((first, w))
    k = max(len(w) for _, w in rows)
    weights = np.zeros((dst, k), np.float32)
    for i, (_, w) in enumerate(rows):
        weights[i, : len(w)] = w
    return np.array([f for f, _ in rows], np.intp), weights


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
