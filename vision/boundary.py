"""Finger side boundaries → the finger's centreline near its tip, its pointing direction and the thumbs' slope.

The body mask of a view (:mod:`vision.detect`) holds the finger silhouettes; their side boundaries are
its edges. A finger is followed from its tip ball outward with circles of growing radius ρ around the
tip: where a circle crosses the finger it cuts an arc of the mask whose angular middle lies on the
centreline (a tube is symmetric about its axis). The arcs give centreline points at chord length ρ, and
the width of each arc is checked against the finger's diameter, so a crossing that merges with another
finger is noticed rather than followed.

* Tip direction: on a constant-curvature finger the chord from the tip to a point at chord length ρ turns
  away from the tip tangent by asin(κρ/2) ≈ κρ/2, so the chord angle is extrapolated linearly to ρ = 0.
  Views give 2D directions; :func:`combine_directions` intersects their planes into one 3D unit vector.
* Thumb slope α (the paper's skeleton method): the traced corridor of the thumb's mask in the left/right
  view is thinned (``skimage.morphology.skeletonize``), the tip centre added, and ``cv2.fitLine`` gives
  the line; α is its angle in the hand's y–z plane from +y toward +z (:mod:`kinematics.slope`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from skimage.morphology import skeletonize

from kinematics.slope import wrap_line_angle
from vision.calib import View, ViewCalib
from vision.kernels import annulus_pixels, directions_kernel, geodesic_kernel, local_axis_kernel, trace_kernel


@dataclass(frozen=True)
class Trace:
    """Centreline points of a finger traced from its tip in one view (flipped-view pixels).

    ``rho`` (K,) chord lengths from the tip (px), ``angle`` (K,) the direction from the tip to each
    point (rad, image axes), ``points`` (K, 2); ``merged`` (K,) where the arc was wider than a finger.
    """

    tip: np.ndarray
    rho: np.ndarray
    angle: np.ndarray
    points: np.ndarray
    merged: np.ndarray


@functools.lru_cache(maxsize=32)
def _rings(
    start_px: float, max_px: float, step_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The circles :func:`trace_finger` samples, computed once per (start, end, step): radii (K,), where
    each circle begins in the stacked samples (K + 1,), and the samples' offsets x, y (N,) px (at least 48
    per circle, about one per pixel of circumference, from angle −π)."""
    radii: list[float] = []
    rho = start_px
    while rho <= max_px:
        radii.append(rho)
        rho += step_px
    sizes = [max(48, int(2 * np.pi * r)) for r in radii]
    phi = (
        np.concatenate([np.linspace(-np.pi, np.pi, m, endpoint=False) for m in sizes])
        if radii
        else np.zeros(0)
    )
    rho_all = np.repeat(np.array(radii), sizes)
    bounds = np.cumsum([0, *sizes])
    return np.array(radii), bounds, rho_all * np.cos(phi), rho_all * np.sin(phi)


def trace_finger(
    body: np.ndarray,
    tip_uv: np.ndarray,
    start_px: float,
    finger_radius_px: float,
    max_px: float,
    step_px: float = 3.0,
    prior_angle: float | None = None,
    max_turn: float = 0.6,
) -> Trace | None:
    """Follow a finger from ``tip_uv`` (2,) in a body mask (h, w) bool; None when no body leaves the tip.

    Circles of radius ``start_px``, ``start_px + step_px``, … up to ``max_px`` are sampled (:func:`_rings`).
    On each, of its runs of body pixels, the arc nearest the previous arc's direction (within 1.6 rad of
    ``prior_angle`` on the first circle, ``max_turn`` after) and closest to one finger's angular width is
    taken; without a prior, the arc closest to one finger's width. The first circle without such an arc
    ends the trace. Runs compiled (:func:`vision.kernels.trace_kernel`).
    """
    radii, bounds, offset_x, offset_y = _rings(float(start_px), float(max_px), float(step_px))
    if len(radii) == 0:
        return None
    rho_a, angles, merged = trace_kernel(
        np.ascontiguousarray(body, dtype=np.bool_),
        float(tip_uv[0]),
        float(tip_uv[1]),
        radii,
        bounds,
        offset_x,
        offset_y,
        float(finger_radius_px),
        math.nan if prior_angle is None else float(prior_angle),
        float(max_turn),
    )
    if len(rho_a) == 0:
        return None
    ang = np.unwrap(angles)
    pts = tip_uv[None, :] + rho_a[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    return Trace(np.asarray(tip_uv, float), rho_a, ang, pts, merged)


@dataclass(frozen=True)
class LocalFrame:
    """What a view's image directions at one pixel mean in the hand frame: the image axes ``u_vec``, ``v_vec``
    (3,) and the viewing direction ``look`` (3,) = u × v; an image direction (p, q) there lies in the plane
    through ``look`` and ``p u + q v``. An orthographic view is its own frame everywhere."""

    u_vec: np.ndarray
    v_vec: np.ndarray
    look: np.ndarray


#: a view, or a view's frame at one pixel (:func:`image_frame`): what direction combining needs
Frame = ViewCalib | LocalFrame

#: the step (px) along an image direction to the second pixel whose ray spans its plane
_PLANE_STEP_PX = 8.0


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of 3-vectors (..., 3), by its own formula (a₁b₂ − a₂b₁, a₂b₀ − a₀b₂, a₀b₁ − a₁b₀: the
    same products and differences, so the same values) without its generic machinery (a fifth of its
    cost on a few vectors)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def image_frame(view: View, uv: np.ndarray, d2: np.ndarray) -> tuple[Frame, np.ndarray]:
    """The frame in which an image direction ``d2`` (2,) at pixel ``uv`` (2,) of ``view`` is read, and the
    direction in it (2,): :func:`image_frames` of one."""
    return image_frames(view, np.reshape(uv, (1, 2)), np.reshape(d2, (1, 2)))[0]


def image_frames(view: View, uv: np.ndarray, d2: np.ndarray) -> list[tuple[Frame, np.ndarray]]:
    """Per image direction ``d2`` (k, 2) at pixel ``uv`` (k, 2) of ``view``: the frame in which it is read
    and the direction in that frame (2,).

    Orthographic: the view itself, ``d2`` unchanged. Pinhole: the image line through ``uv`` along ``d2`` is
    the projection of a plane through the camera centre (lens distortion undone by the model's ``rays``):
    ``look`` is the ray at ``uv``, ``u_vec`` the unit vector in that plane normal to it, toward the ray at
    ``uv + d2``, and the direction in that frame is (1, 0). One back-projection for all of them."""
    d2 = np.asarray(d2, float).reshape(-1, 2)
    if isinstance(view, ViewCalib):
        return [(view, d) for d in d2]
    uv = np.asarray(uv, float).reshape(-1, 2)
    d2 = d2 / np.maximum(np.hypot(d2[:, :1], d2[:, 1:]), 1e-12)
    _, r = view.rays(np.vstack([uv, uv + _PLANE_STEP_PX * d2]))
    look, ahead = r[: len(uv)], r[len(uv) :]
    e = ahead - (ahead * look).sum(axis=1, keepdims=True) * look
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    v = cross3(look, e)
    one = np.array([1.0, 0.0])
    return [(LocalFrame(e[k], v[k], look[k]), one) for k in range(len(uv))]


def direction_in_hand(view: ViewCalib, d2: np.ndarray) -> np.ndarray:
    """A view's 2D image direction (2,) as a hand-frame vector (3,) in the view's plane."""
    return d2[0] * view.u_vec + d2[1] * view.v_vec


def line_in_yz(view: View, uv: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """An image line through ``uv`` (2,) along ``d2`` (2,) of a view that shows the hand's y–z plane, as a
    hand direction (3,) whose y, z give its slope. Orthographic: :func:`direction_in_hand`. Pinhole: the line
    where the plane through the camera centre and the image line meets the plane x = const (the thumb's)."""
    if isinstance(view, ViewCalib):
        return direction_in_hand(view, d2)
    frame, _ = image_frame(view, uv, d2)
    normal = cross3(frame.look, frame.u_vec)
    return cross3(normal, np.array([1.0, 0.0, 0.0]))


def combine_directions(items: list[tuple[Frame, np.ndarray, float]]) -> tuple[np.ndarray, float] | None:
    """One 3D unit direction from 2D directions [(view, d2 (2,), weight)] seen in at least two planes.

    Each view constrains the direction to the plane through its viewing axis and its measured image
    direction; the least-squares intersection is the smallest eigenvector. Views are reweighted by how
    long the direction looks in them (a finger pointing at a camera shows it no direction). Returns the
    direction and a conditioning figure (0..1, the gap between the two smallest eigenvalues).
    """
    return combine_directions_many([items])[0]


def combine_directions_many(
    groups: list[list[tuple[Frame, np.ndarray, float]]],
) -> list[tuple[np.ndarray, float] | None]:
    """:func:`combine_directions` of several fingers at once (each group one finger's views).

    Per finger, up to four rounds: the direction is the smallest eigenvector of the views' weighted plane
    normals (twice, each view reweighted by how long the direction looks in it); with fewer than two views
    still weighing over 0.05 there is none; when every view agrees within 4° it is the answer, else the
    view that disagrees most is dropped. Compiled: :func:`vision.kernels.directions_kernel`.
    """
    out: list[tuple[np.ndarray, float] | None] = [None] * len(groups)
    idx = [g for g, items in enumerate(groups) if len(items) >= 2]
    if not idx:
        return out
    items = [item for g in idx for item in groups[g]]
    bounds = np.cumsum([0] + [len(groups[g]) for g in idx])
    d, ok, cond = directions_kernel(
        np.array([d2 for _, d2, _ in items], float).reshape(-1, 2),
        np.array([view.u_vec for view, _, _ in items]),
        np.array([view.v_vec for view, _, _ in items]),
        np.array([view.look for view, _, _ in items]),
        np.array([w for _, _, w in items], float),
        bounds,
        math.radians(4.0),
    )
    for r in np.flatnonzero(ok).tolist():
        out[idx[r]] = (d[r], float(cond[r]))
    return out


def thumb_slope(
    body: np.ndarray,
    view: View,
    trace: Trace,
    finger_radius_px: float,
) -> tuple[float, int] | None:
    """The slope angle α (rad) of a thumb's centreline in the hand's y–z plane, from a view that shows
    y–z, and the number of skeleton points used; None when too little of the thumb is seen.
    """
    keep = ~trace.merged
    if trace.merged.any():
        keep[int(np.argmax(trace.merged)) :] = False
    pts = trace.points[keep]
    if len(pts) < 4:
        return None
    h, w = body.shape
    r = int(np.ceil(finger_radius_px * 1.3))
    lo = np.maximum(np.floor(pts.min(axis=0)) - r - 2, 0).astype(int)
    hi = np.minimum(np.ceil(pts.max(axis=0)) + r + 3, [w, h]).astype(int)
    corridor = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
    poly = np.round(pts - lo).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(corridor, [poly], False, 1, 2 * r)
    corridor &= body[lo[1] : hi[1], lo[0] : hi[0]].astype(np.uint8)
    skel = skeletonize(corridor.astype(bool))
    ys, xs = np.nonzero(skel)
    if len(xs) < 5:
        return None
    sk = np.stack([xs, ys], -1).astype(np.float32) + lo.astype(np.float32)
    # the ball hides the last stretch of the centreline: fill it in from the tip to the trace's start
    n_fill = max(2, int(trace.rho[0]))
    fill = trace.tip[None, :] + np.linspace(0.0, 1.0, n_fill)[:, None] * (pts[0] - trace.tip)[None, :]
    allpts = np.vstack([sk, fill.astype(np.float32)])
    vx, vy, _, _ = cv2.fitLine(allpts, cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    e = line_in_yz(view, trace.tip, np.array([vx, vy], float))
    return float(wrap_line_angle(np.arctan2(e[2], e[1]))), len(xs)


@dataclass(frozen=True)
class LocalAxis:
    """The finger's axis near its tip in one view: ``direction`` (2,) unit, image axes, pointing out of
    the tip; ``exit_angle`` (rad) where the body leaves the ball; ``weight`` 0..1; ``reach_px`` how far
    from the tip the body was followed."""

    direction: np.ndarray
    exit_angle: float
    weight: float
    reach_px: float


@dataclass(frozen=True)
class AxisRequest:
    """The arguments of one :func:`local_axis` call (see there), for :func:`local_axes`."""

    body: np.ndarray
    tip_uv: np.ndarray
    start_px: float
    stop_px: float
    finger_radius_px: float
    prior_angle: float | None = None
    band_px: float = 2.0


def local_axis(
    body: np.ndarray,
    tip_uv: np.ndarray,
    start_px: float,
    stop_px: float,
    finger_radius_px: float,
    prior_angle: float | None = None,
    band_px: float = 2.0,
) -> LocalAxis | None:
    """The finger's pointing direction at its tip from the body mask (h, w) bool around ``tip_uv`` (2,).

    Over the body pixels of the annulus ``start_px``..``stop_px`` around the tip: bands of
    ``band_px`` give the angular middle of the finger's crossing (the centreline at chord length ρ), the
    band means are fitted linearly in ρ and extrapolated to ρ = 0 (the tangent, see the module's notes).
    A band whose pixel count does not fit one finger (merged with another, partly hidden) ends the fit.
    """
    req = AxisRequest(body, tip_uv, start_px, stop_px, finger_radius_px, prior_angle, band_px)
    return local_axes([req])[0]


def local_axes(requests: list[AxisRequest]) -> list[LocalAxis | None]:
    """:func:`local_axis` for many tips and views at once, each exactly as alone.

    The body pixels of every annulus are gathered by a compiled loop (:func:`vision.kernels.annulus_pixels`),
    their angles taken in one ``np.arctan2`` over all of them (vectorised: a tenth of what atan2 costs
    pixel by pixel), and each request's fit is a compiled loop again (:func:`vision.kernels.local_axis_kernel`).
    """
    if not requests:
        return []
    room = [(2 * math.ceil(r.stop_px) + 3) ** 2 for r in requests]
    dx, dy, rho = np.empty(sum(room)), np.empty(sum(room)), np.empty(sum(room))
    contiguous: dict[int, np.ndarray] = {}  # one C-ordered copy per mask (the kernel's layout), if needed
    bounds = [0]  # request k's pixels are bounds[k]:bounds[k + 1], packed one after the other
    for r in requests:
        body = contiguous.get(id(r.body))
        if body is None:
            body = contiguous[id(r.body)] = np.ascontiguousarray(r.body, dtype=np.bool_)
        at = bounds[-1]
        n = annulus_pixels(
            body, float(r.tip_uv[0]), float(r.tip_uv[1]), float(r.start_px), float(r.stop_px), dx, dy, rho, at
        )
        bounds.append(at + n)
    ang = np.arctan2(dy[: bounds[-1]], dx[: bounds[-1]])
    out: list[LocalAxis | None] = []
    for k, r in enumerate(requests):
        a, b = bounds[k], bounds[k + 1]
        found, psi0, exit_angle, weight, reach = local_axis_kernel(
            ang[a:b],
            rho[a:b],
            float(r.start_px),
            float(r.stop_px),
            float(r.finger_radius_px),
            math.nan if r.prior_angle is None else float(r.prior_angle),
            float(r.band_px),
        )
        if not found:
            out.append(None)
            continue
        # the chord angle extrapolated to the tip is the tangent pointing into the body; the axis points out
        direction = -np.array([math.cos(psi0), math.sin(psi0)])
        out.append(LocalAxis(direction, exit_angle, weight, reach))
    return out


def thumb_component(
    body: np.ndarray,
    tip_uv: np.ndarray,
    exit_angle: float,
    start_px: float,
    finger_radius_px: float,
    length_px: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The thumb's silhouette in a y–z view: the body pixels leaving the tip ball at ``exit_angle``,
    within the thumb's own length of the ball.

    Nothing marks where a thumb meets its palm actuator (both are silicone of one colour, and the tubes run
    into each other), so the component is cut by path length: the body pixels reachable from the seed by a
    path through the body no longer than the thumb's length less its radius (:func:`geodesic_kernel`;
    a path from the seed runs along the thumb, so this stops short of its base and of the actuator). A long
    finger crossing the thumb makes the area exceed one thumb's, and None is returned. Returns the component
    mask (crop) and the crop's offset (2,) px.
    """
    h, w = body.shape
    reach = int(np.ceil(length_px + 2 * finger_radius_px))
    u, v = float(tip_uv[0]), float(tip_uv[1])
    x0, x1 = max(0, int(u) - reach), min(w, int(u) + reach + 1)
    y0, y1 = max(0, int(v) - reach), min(h, int(v) + reach + 1)
    crop = np.ascontiguousarray(body[y0:y1, x0:x1]).astype(np.uint8)
    seed_r = start_px + 2.0
    sx = round(u + seed_r * np.cos(exit_angle)) - x0
    sy = round(v + seed_r * np.sin(exit_angle)) - y0
    if not (0 <= sx < crop.shape[1] and 0 <= sy < crop.shape[0]) or not crop[sy, sx]:
        return None
    reached = np.zeros_like(crop)
    limit = max(2.0 * finger_radius_px, length_px - seed_r - finger_radius_px)
    area = geodesic_kernel(crop, int(sx), int(sy), limit, reached)
    if area == 0 or area > 1.5 * 2 * finger_radius_px * length_px:
        return None
    # its bounding box, with one pixel of background around it, so the thinning sees the component's own
    # outline at the edges
    bx, by, bw, bh = cv2.boundingRect(reached)
    padded = np.zeros((bh + 2, bw + 2), bool)
    padded[1:-1, 1:-1] = reached[by : by + bh, bx : bx + bw] > 0
    return padded, np.array([x0 + bx - 1, y0 + by - 1], float)


def thumb_slope_from_component(
    comp: np.ndarray,
    offset: np.ndarray,
    view: View,
    tip_uv: np.ndarray,
    start_px: float,
    min_px: float,
) -> tuple[float, int] | None:
    """Slope α (rad) from a thumb's component in a y–z view (the paper's method): its skeleton
    (``skimage.morphology.skeletonize``), the stretch the ball hides filled in from the tip, one
    total-least-squares line (``cv2.fitLine``); with the number of skeleton points used.

    The component ends short of the base (:func:`thumb_component` cuts it there), so on a strongly bent thumb
    this line turns a few degrees away from the full centreline's that the slope database holds.
    """
    skel = skeletonize(comp)
    ys, xs = np.nonzero(skel)
    if len(xs) < max(5, min_px):
        return None
    sk = np.stack([xs, ys], -1).astype(np.float32) + offset.astype(np.float32)
    tip = np.asarray(tip_uv, np.float32)
    near = sk[np.argmin(np.hypot(sk[:, 0] - tip[0], sk[:, 1] - tip[1]))]
    n_fill = max(2, int(start_px))
    fill = tip[None, :] + np.linspace(0.0, 1.0, n_fill, dtype=np.float32)[:, None] * (near - tip)[None, :]
    vx, vy, _, _ = cv2.fitLine(np.vstack([sk, fill]), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    e = line_in_yz(view, np.asarray(tip_uv, float), np.array([vx, vy], float))
    return float(wrap_line_angle(np.arctan2(e[2], e[1]))), len(xs)
