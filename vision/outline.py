"""A ball's outline in a view through the view's camera model: where its centre lies and what shape it has.

A sphere seen by a pinhole camera is outlined by the circle where its tangent cone from the camera centre
touches it; projected (lens distortion included) that circle is an ellipse off the optical axis, longer
along the radius from the principal point, centred a little farther out than the sphere centre's
projection. The simulated camera draws balls and tubes with these outlines (:func:`sim.scene.outlines`)
and the detector fits the balls with them (:mod:`vision.ball_refit`). Orthographic views: circles of
``radius / mm_per_px`` about the projected centre.
"""

from __future__ import annotations

import numpy as np

from vision.calib import View
from vision.kernels import outline_kernel

#: points of the tangent circle projected to measure a ball's outline
OUTLINE_POINTS = 4
_RING = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)
_COS, _SIN = np.cos(_RING), np.sin(_RING)


def projected_outline(
    view: View, centre: np.ndarray, radius_mm: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """A ball of ``radius_mm`` at hand point ``centre`` (3,) mm in ``view``: the offset (2,) px of its
    outline's centre from ``view.project(centre)``, the outline's shape as the symmetric (2, 2) map that
    makes it a circle (identity for a round outline), and that circle's radius ρ (px, √(a b) of the
    outline's semi-axes a, b). One ball of :func:`outline_shapes`."""
    off, shape, rho = outline_shapes(view, np.asarray(centre, float)[None], np.array([radius_mm]))
    return off[0], shape[0], float(rho[0])


def outline_shapes(
    view: View, centres: np.ndarray, radius_mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The outlines of balls of ``radius_mm`` (N,) at hand points ``centres`` (N, 3) mm in ``view``: the
    offsets (N, 2) px of their centres from ``view.project(centres)``, the symmetric maps (N, 2, 2) that
    make them round, and their round radii ρ (N,) px (NaN behind the camera).

    Orthographic views: no offset, circles of ``radius_mm / mm_per_px``. Pinhole views: the circle where
    each ball's tangent cone from the camera centre touches it (centre ``C + (P − C)(1 − r²/D²)``, radius
    ``r √(1 − r²/D²)``, across the line of sight), projected at :data:`OUTLINE_POINTS` points: an ellipse
    (off the optical axis an outline is longer along the radius from the principal point, by 1/cos of
    the angle off the axis less what the lens distortion takes back; 2–6 % in the simulated rig's mirror
    views), whose centre and axes are its points' mean and covariance (a ring sampled at even angles:
    a²/2 and b²/2 on its axes)."""
    p = np.asarray(centres, float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius_mm, float), (len(p),))
    n = len(p)
    own = getattr(view, "outline_shapes", None)  # a view with its own optics (vision.refraction)
    if own is not None:
        return own(p, r)
    if view.model != "pinhole":
        return np.zeros((n, 2)), np.broadcast_to(np.eye(2), (n, 2, 2)).copy(), r / view.mm_per_px_at(p)
    k, dist = view.intrinsics
    offset, shape, rho = np.empty((n, 2)), np.empty((n, 2, 2)), np.empty(n)
    # compiled (vision.kernels): a frame asks for a few balls' outlines per view, a dozen times, and numpy's
    # per-call overhead was a millisecond a call
    outline_kernel(
        np.ascontiguousarray(p), np.ascontiguousarray(r), view.rotation, view.translation, k, dist,
        view.center, _COS, _SIN, offset, shape, rho,
    )  # fmt: skip
    return offset, shape, rho


__all__ = ["OUTLINE_POINTS", "outline_shapes", "projected_outline"]
