"""Savitzky–Golay smoothing of one angle series with explicit gap handling.

A series is sampled per camera frame; frames that failed hold NaN. The rule (documented in the report):

* a hole of at most ``bridge_max_frames`` consecutive NaN frames between valid frames is *bridged* by linear
  interpolation so the filter can run across it; the bridged frames are returned marked, and the smoothed
  value there is kept (a short bridge inside a smooth motion is not a made-up measurement but the filter's
  estimate, flagged as such);
* a longer hole splits the series into segments, each filtered on its own; the hole stays NaN;
* a segment shorter than the window is filtered with the largest odd window that fits it; a segment too short
  for the polynomial order (≤ ``polyorder`` frames) is left unsmoothed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import savgol_filter

from analysis.errors import AnalysisError


@dataclass(frozen=True)
class Smoothed:
    """``values`` (N,) smoothed (NaN in long holes); ``bridged`` (N,) bool frames filled across a short hole;
    ``segments`` list of (start, stop) index ranges filtered separately."""

    values: np.ndarray
    bridged: np.ndarray
    segments: list[tuple[int, int]]


def nan_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) ranges of consecutive True in a boolean mask (N,)."""
    padded = np.concatenate([[False], mask.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def smooth(y: ArrayLike, window: int = 11, polyorder: int = 1, bridge_max_frames: int = 2) -> Smoothed:
    """Smooth ``y`` (N,) per the module's rule with ``scipy.signal.savgol_filter(mode="interp")``."""
    y = np.asarray(y, dtype=float)
    if y.ndim != 1:
        raise AnalysisError(f"smooth: expected a 1-D series, got shape {y.shape}")
    if window < 1 or window % 2 == 0 or polyorder >= window:
        raise AnalysisError(
            f"smooth: window must be odd and above polyorder, got window={window}, polyorder={polyorder}"
        )
    filled = y.copy()
    bridged = np.zeros(y.size, dtype=bool)
    valid = np.isfinite(y)
    for a, b in nan_runs(~valid):
        interior = a > 0 and b < y.size
        if interior and b - a <= bridge_max_frames:
            filled[a:b] = np.interp(np.arange(a, b), [a - 1, b], [y[a - 1], y[b]])
            bridged[a:b] = True
    out = np.full(y.size, np.nan)
    segments = nan_runs(np.isfinite(filled))
    for a, b in segments:
        n = b - a
        w = min(window, n if n % 2 else n - 1)
        if w <= polyorder:
            out[a:b] = filled[a:b]
        else:
            out[a:b] = savgol_filter(filled[a:b], w, polyorder, mode="interp")
    return Smoothed(out, bridged, segments)
