"""Finger contribution: each finger's share of the total bending, over the trial and per stage.

A finger's bending in a window of frames is the mean of |θ| over the frames where it has a value (a suction
bend outward counts as bending as much as an inward one). Its share is that mean divided by the sum of the
means of all fingers compared, so the shares of one hand in one window add up to 1. When no finger bends at
all the shares are undefined (NaN, and the report says so).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def mean_bending(angle_deg: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean |θ| deg over the finite frames of ``angle_deg`` (N,) selected by ``mask`` (N,) bool; NaN if
    none."""
    a = np.abs(np.asarray(angle_deg, dtype=float))
    if mask is not None:
        a = a[mask]
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


def shares(angles: Mapping[str, np.ndarray], mask: np.ndarray | None = None) -> dict[str, float]:
    """Share of the total bending per finger (names of ``angles``) within ``mask``; NaN-free sums to 1.

    A finger without any value in the window is left out of the total and gets NaN.
    """
    means = {name: mean_bending(a, mask) for name, a in angles.items()}
    total = sum(v for v in means.values() if np.isfinite(v))
    if not total > 0:
        return {name: float("nan") for name in means}
    return {name: (v / total if np.isfinite(v) else float("nan")) for name, v in means.items()}


def shares_by_stage(
    angles: Mapping[str, np.ndarray], labels: np.ndarray, stages: Sequence[str]
) -> dict[str, dict[str, float]]:
    """``{stage: shares(...)}`` for each stage name, frames selected by ``labels`` (N,) == stage."""
    return {st: shares(angles, labels == st) for st in stages}
