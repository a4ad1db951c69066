"""Slope angles of projected centrelines: the paper's α = arctan k for the thumbs.

A centreline seen in a view that shows the hand's y–z plane (left, right) is fitted with a total
least-squares line, as OpenCV's ``fitLine`` with ``DIST_L2`` does, and its slope angle is measured from
the hand's +y axis toward +z. Angles of lines are only defined modulo π, so they live in
(-π/2, π/2] and are compared with :func:`line_angle_diff`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: Points along a centreline for its slope: one definition for the database, the refinement and
#: the renderer's ground truth, so that all three measure the same α.
SLOPE_SAMPLES = 16


def line_angle(points: ArrayLike) -> np.ndarray:
    """Slope angle (rad, in (-π/2, π/2]) of the total-least-squares line through points (..., n, 2).

    Column 0 is the abscissa (hand y), column 1 the ordinate (hand z).
    """
    pts = np.asarray(points, dtype=float)
    centred = pts - pts.mean(axis=-2, keepdims=True)
    sxx = np.sum(centred[..., 0] ** 2, axis=-1)
    syy = np.sum(centred[..., 1] ** 2, axis=-1)
    sxy = np.sum(centred[..., 0] * centred[..., 1], axis=-1)
    # The principal axis of the scatter: half the angle of the doubled-angle vector.
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return wrap_line_angle(angle)


def wrap_line_angle(angle: ArrayLike) -> np.ndarray:
    """An angle of a line (rad) brought into (-π/2, π/2]."""
    a = np.asarray(angle, dtype=float)
    return np.pi / 2 - np.mod(np.pi / 2 - a, np.pi)


def line_angle_diff(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """The signed difference a − b (rad) of two line angles, in [-π/2, π/2)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return np.mod(d + np.pi / 2, np.pi) - np.pi / 2
