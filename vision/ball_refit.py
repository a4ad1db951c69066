"""Each triangulated fingertip's ball fitted again in every view with the outline the model projects there.

The first fits (:mod:`vision.detect`) know no depth: in a pinhole view a ball's radius changes with its
distance (0.86–1.30 times the view's radius at the hand's origin on the simulated rig), so a cap (a ball
partly covered by its own finger or a neighbour) or a ball touching another in its blob is fitted with a
guessed radius, and its centre slides along the cut. Once the views agree on a tip's 3D position ``P``,
each view knows where and how large that ball's outline is: the ball's tangent cone from the view's camera
centre meets the sphere in a circle, and that circle projected through the view's model (lens distortion
included) is the outline (:func:`vision.outline.outline_shapes`). Its mean radius ``r`` and the offset of its centre
from ``project(P)`` (the silhouette of an off-axis sphere is an ellipse whose centre lies a little farther
out than the centre's projection) follow, and each view's contour of the ball mask near the prediction is
fitted with that fixed outline (made round by the linear map of :func:`vision.outline.outline_shapes`, then
:func:`vision.detect.fit_disks`, robust: the cut edge is not on the circle), from the predicted centre. The offset taken off the fitted centre gives the pixel of ``P`` that the
triangulation's refinement uses.

A view that had not supported the tip (its blob merged with another ball's, its cap too small for the
first fit's guessed radius) supports it now if the fit follows enough of the circle near the prediction.
Orthographic views have one radius and no offset, and go through the same steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vision.ball_edge import edge_points
from vision.calib import Calibration, View
from vision.detect import Detections, TipDetection, fit_disks, median_offset
from vision.kernels import arc_fit_kernel
from vision.outline import outline_shapes
from vision.refit_kernels import arcs_kernel, growth_kernel, inside_kernel, owned_kernel, seed_rows_kernel
from vision.transmit import Tip3D
from vision.triangulate import view_tables


@dataclass(frozen=True)
class Refit:
    """One ball fitted again in one view: ``uv`` (2,) flipped-view px of the ball's centre (the outline's
    offset taken off), ``support`` 0..1 of the fixed-radius fit, ``radius_px`` the model's outline radius."""

    uv: np.ndarray
    support: float
    radius_px: float


def _contour_points(mask: np.ndarray, uv: np.ndarray, reach: float) -> np.ndarray | None:
    """The outline points (N, 2) flipped-view px of the mask's blobs within ``reach`` px of ``uv``
    (a box around it), None when the box holds no mask pixel or lies outside the view."""
    h, w = mask.shape
    u, v = float(uv[0]), float(uv[1])
    x0, y0 = max(0, math.floor(u - reach)), max(0, math.floor(v - reach))
    x1, y1 = min(w, math.ceil(u + reach) + 1), min(h, math.ceil(v + reach) + 1)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    # the box's pixels inside a 1-px frame of zeros: a blob cut by the box still gives a closed outline,
    # whose stretch along the box's edge is off the circle and weighs nothing in the robust fit (one
    # copy; a box without mask pixels gives no contour)
    padded = np.zeros((y1 - y0 + 2, x1 - x0 + 2), np.uint8)
    padded[1:-1, 1:-1] = mask[y0:y1, x0:x1]
    contours, _ = cv2.findContours(padded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0 - 1, y0 - 1))
    pts = [c for c in contours if len(c) >= 5]
    if not pts:
        return None
    p = (np.concatenate(pts) if len(pts) > 1 else pts[0]).reshape(-1, 2)
    # the stretches along the box's (or the view's) edge are where the box cut a blob, not an outline
    return inside_kernel(p, x0, y0, x1, y1)


#: the band about the fitted circle in which a ball's outline points count in the last fit
#: (:func:`_arc_fit`): from ``ARC_BAND_IN_PX`` inside the circle to ``ARC_BAND_OUT_PX`` outside it. What
#: hides part of a ball only ever cuts its outline inside the circle, so the band is narrower inside where
#: the points are placed on the image's edges (:func:`vision.ball_edge.edge_points`, a tenth of a pixel
#: apart from the circle on a clean frame): a ball's own finger in front of its lower rim cuts the outline
#: 0.8–1 px inside the circle over the finger's width (a side view of a bent finger, the ball 98 % seen),
#: and a symmetric band counted those points (its centre 0.3 px up the finger, θ 0.4° low on the
#: simulated rig's bent fingers). A mask's own outline (no image) runs through its edge pixels' centres,
#: half a pixel either side of the circle, and keeps the symmetric band ``ARC_BAND_OUT_PX``.
ARC_BAND_IN_PX = 0.4
ARC_BAND_OUT_PX = 0.8
#: the last fit's Gauss–Newton steps at most: each step leaves out the cut points that the one before
#: brought outside the band, so from the robust fit's centre (up to half a pixel off beside a cut rim)
#: the fit needs four or five steps to settle, to a thousandth of a pixel
ARC_STEPS = 8


def _arc_fit(
    points: np.ndarray,
    centre: np.ndarray,
    radius: float,
    band_in: float,
    band_out: float,
    iters: int = ARC_STEPS,
) -> np.ndarray:
    """A fixed-radius circle's centre (2,) refitted to the outline points (N, 2) from ``band_in`` px
    inside it to ``band_out`` px outside, all weighed alike (Gauss–Newton, ``iters`` steps). What hides
    part of a ball cuts its outline inside the circle: near the ends of the visible arc of a cap, and
    along the rim that a ball's own finger covers, the cut runs within a pixel or so of the circle, where
    the robust fit's weights (1.5 px) still count it, and those points, all inside, push the centre away
    from the cut (0.18 px median on the simulated rig's caps, 0.3 px on bent fingers' whole balls). Only
    the arc lies on the circle to a few tenths of a pixel.

    The steps are compiled (:func:`vision.kernels.arc_fit_kernel`: a ball's 20-odd fits a frame paid
    numpy's per-call overhead, 0.3 ms each); an arc too short to fix both directions is finished here
    with lstsq's least-norm steps."""
    cx, cy, left = arc_fit_kernel(
        np.ascontiguousarray(points, dtype=float),
        float(centre[0]),
        float(centre[1]),
        radius,
        band_in,
        band_out,
        iters,
    )
    return _arc_steps(points, np.array([cx, cy]), radius, band_in, band_out, left)


def _arc_steps(
    points: np.ndarray, c: np.ndarray, radius: float, band_in: float, band_out: float, left: int
) -> np.ndarray:
    """The last ``left`` steps of :func:`_arc_fit` from centre ``c`` (2,) px, by numpy: the arc too short
    for the kernel's normal equations."""
    for _ in range(left):
        d = points - c
        dist = np.hypot(d[:, 0], d[:, 1])
        near = (dist - radius > -band_in) & (dist - radius < band_out)
        if near.sum() < 8:
            break
        u = d[near] / np.maximum(dist[near], 1e-9)[:, None]
        res = dist[near] - radius
        # d(dist)/d(c) = −u: the Gauss–Newton step δ of Σ (dist − r)² solves −u δ = −res, by its 2×2
        # normal equations where they fix both directions (the kernel's), else lstsq's least-norm step
        a, b, e = u[:, 0] @ u[:, 0], u[:, 0] @ u[:, 1], u[:, 1] @ u[:, 1]
        f, g = u[:, 0] @ res, u[:, 1] @ res
        det = a * e - b * b
        if det > 1e-9 * (a + e) ** 2:
            step = np.array([(e * f - b * g) / det, (a * g - b * f) / det])
        else:
            step = np.linalg.lstsq(u, res, rcond=None)[0]
        c += step
        if np.hypot(*step) < 1e-3:
            break
    return c


def _outline_growth(
    views: list[str], pts: list[np.ndarray], centres: np.ndarray, radius: np.ndarray, whole: np.ndarray
) -> np.ndarray:
    """How far (px) each fit's outline lies outside its circle, (S,): the mean over its view's whole
    balls of their outline points' distance from the centre less the radius, or where its view has none,
    the median over the frame's (:func:`vision.detect.median_offset`: three or more, else 0). Per view:
    each mirror path has its own light and contrast, and the mask's threshold meets each view's blurred
    edges at its own place (0.5–1.2 px inside the model's outline on the simulated rig)."""
    bounds = np.zeros(len(pts) + 1, np.intp)
    np.cumsum([len(p) for p in pts], out=bounds[1:])
    # each whole ball's mean in one compiled loop (numpy's distances and mean to the bit), not five array
    # calls per ball
    means = growth_kernel(np.concatenate(pts), bounds, centres, radius, whole, 1.5)
    per_view: dict[str, list[float]] = {}
    for j in np.flatnonzero(~np.isnan(means)).tolist():
        per_view.setdefault(views[j], []).append(float(means[j]))
    frame = median_offset([d for ds in per_view.values() for d in ds])
    mean = {v: float(np.clip(np.mean(ds), -1.5, 1.5)) for v, ds in per_view.items()}
    return np.array([mean.get(v, frame) for v in views])


@dataclass(frozen=True)
class _Predicted:
    """The requested balls' predicted outlines, request by request: ``offset`` (R, 2) px of the outline's
    centre from the ball centre's projection, ``shape`` (R, 2, 2) the map that makes it round, ``seed``
    (R, 2) px the outline's centre, ``rho`` (R,) px its round radius (NaN behind the camera), ``max_px``
    (R,) the largest shift allowed, px at the ball."""

    offset: np.ndarray
    shape: np.ndarray
    seed: np.ndarray
    rho: np.ndarray
    max_px: np.ndarray


def _predicted(
    requests: list[tuple[View, np.ndarray, np.ndarray]], radius_mm: float, max_shift_mm: float
) -> _Predicted:
    """The outlines of :func:`refit_balls`' requests, each view's balls in one call (a projection per
    view, not per ball)."""
    by_view: dict[str, list[int]] = {}
    for k, (view, _, _) in enumerate(requests):
        by_view.setdefault(view.name, []).append(k)
    n = len(requests)
    views = [requests[ks[0]][0] for ks in by_view.values()]
    row_view = np.empty(n, np.intp)
    for j, ks in enumerate(by_view.values()):
        row_view[ks] = j
    centres = np.array([c for _, _, c in requests], float).reshape(-1, 3)
    # every ball's projection and scale in one compiled call (projectPoints' pixels to the bit), not two
    # array calls per view
    projected, scale = np.empty((n, 2)), np.empty(n)
    seed_rows_kernel(centres, row_view, *view_tables(tuple(views)), projected, scale)
    out = _Predicted(
        np.empty((n, 2)), np.empty((n, 2, 2)), np.empty((n, 2)), np.empty(n), max_shift_mm / scale
    )
    for view, ks in zip(views, by_view.values(), strict=True):
        offsets, shapes, rho = outline_shapes(view, centres[ks], np.full(len(ks), radius_mm))
        out.offset[ks], out.shape[ks], out.rho[ks] = offsets, shapes, rho
        out.seed[ks] = projected[ks] + offsets
    return out


def _round_outlines(
    requests: list[tuple[View, np.ndarray, np.ndarray]],
    images: list[np.ndarray | None] | None,
    pred: _Predicted,
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """The requests that have an outline (indices (K,)), each one's outline points (N_k, 2) px made
    round about its predicted centre (the mask's contour within 1.5 radii and 3 px of it, moved to the
    image's edge where there is an image: :func:`vision.ball_edge.edge_points`; then the outline's map),
    and which of them (N_k,) bool were moved (none without an image). A request under 8 points has none."""
    keep: list[int] = []
    pts: list[np.ndarray] = []
    moved: list[np.ndarray] = []
    ok = np.isfinite(pred.seed).all(axis=1) & np.isfinite(pred.rho)
    for k in np.flatnonzero(ok).tolist():
        seed = pred.seed[k]
        image = images[k] if images is not None else None
        mask_pts = _contour_points(requests[k][1], seed, 1.5 * float(pred.rho[k]) + 3.0)
        if mask_pts is None or len(mask_pts) < 8:
            continue
        p = mask_pts if image is None else edge_points(image, mask_pts, seed)
        pts.append(seed + (p - seed) @ pred.shape[k])
        moved.append((p != mask_pts).any(axis=1) if image is not None else np.zeros(len(p), np.bool_))
        keep.append(k)
    return np.array(keep, dtype=np.intp), pts, moved


def _arc_fits(
    pts: list[np.ndarray], centres: np.ndarray, radius: np.ndarray, which: np.ndarray, band_in: float
) -> None:
    """:func:`_arc_fit` of each fit ``which`` (S,) bool, in place in ``centres`` (S, 2) px: the outline
    points ``pts`` (N_k, 2) px, the circles' ``radius`` (S,) px, the band from ``band_in`` px inside the
    circle to :data:`ARC_BAND_OUT_PX` outside; every fit's kernel steps in one call
    (:func:`vision.refit_kernels.arcs_kernel`), numpy's for the few arcs too short for them."""
    idx = np.flatnonzero(which)
    if not len(idx):
        return
    bounds = np.zeros(len(pts) + 1, np.intp)
    np.cumsum([len(p) for p in pts], out=bounds[1:])
    left = np.zeros(len(idx), np.intp)
    arcs_kernel(np.concatenate(pts), bounds, idx, centres, radius, band_in, ARC_BAND_OUT_PX, ARC_STEPS, left)
    for m in np.flatnonzero(left).tolist():
        j = int(idx[m])
        centres[j] = _arc_steps(pts[j], centres[j].copy(), radius[j], band_in, ARC_BAND_OUT_PX, int(left[m]))


def _pulled(points: np.ndarray, moved: np.ndarray, seed: np.ndarray, grow: float) -> np.ndarray:
    """The outline ``points`` (N, 2) px with those not ``moved`` (N,) bool to the image's edge taken
    ``grow`` px in along the ray from ``seed`` (2,) px: a mask's outline that lies ``grow`` outside the
    ball's, put on it. The same array when nothing is to move."""
    if grow == 0.0 or moved.all():
        return points
    out = points.copy()
    d = out[~moved] - seed
    n = np.hypot(d[:, 0], d[:, 1])[:, None]
    out[~moved] -= grow * d / np.maximum(n, 1e-9)
    return out


#: an outline point within this (px) of another predicted ball's outline in the same mask, and nearer
#: it than its own ball's, is that ball's (:func:`_owned`)
OWNED_PX = 1.0


def _owned(
    requests: list[tuple[View, np.ndarray, np.ndarray]],
    keep: np.ndarray,
    pts: list[np.ndarray],
    moved: list[np.ndarray],
    pred: _Predicted,
    which: np.ndarray,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The outline points of each fit ``which`` (K,) bool without those another requested ball of the same
    mask owns: within :data:`OWNED_PX` of its predicted outline and nearer it than to the fit's own.
    Where two balls' blobs merge (a ball in front of another of its colour), the contour runs on from one
    ball's outline onto the other's, and the last fit's band took the other's stretch near the junction
    (at rest, F4's ball in the simulated rig's back view, its top against F3's, fitted 0.9 px up). The
    other balls' outlines are taken in the fit's own round frame (the maps differ by a few per cent)."""
    group = np.empty(len(keep), np.intp)
    ids: dict[int, int] = {}
    for j, k in enumerate(keep.tolist()):
        group[j] = ids.setdefault(id(requests[k][1]), len(ids))
    if len(ids) == len(keep) or not which.any():  # no mask holds two balls
        return pts, moved
    bounds = np.zeros(len(pts) + 1, np.intp)
    np.cumsum([len(p) for p in pts], out=bounds[1:])
    mine = np.ones(int(bounds[-1]), np.bool_)
    # every fit in one compiled call (a pair of array calls per fit cost 2 ms a frame)
    owned_kernel(
        np.concatenate(pts), bounds, group, pred.seed[keep], np.ascontiguousarray(pred.shape[keep]),
        pred.rho[keep], which, OWNED_PX, mine,
    )  # fmt: skip
    out_pts, out_moved = list(pts), list(moved)
    for j in range(len(pts)):
        m = mine[bounds[j] : bounds[j + 1]]
        if not m.all():
            out_pts[j], out_moved[j] = pts[j][m], moved[j][m]
    return out_pts, out_moved


def refit_balls(
    requests: list[tuple[View, np.ndarray, np.ndarray]],
    radius_mm: float,
    max_shift_mm: float = 1.0,
    min_support: float = 0.3,
    whole_support: float = 0.9,
    images: list[np.ndarray | None] | None = None,
) -> list[Refit | None]:
    """Fit each requested ball again (:mod:`this module <vision.ball_refit>`): ``requests`` [(view, ball
    mask (h, w) bool in flipped-view px, ball centre (3,) mm hand frame)], the balls' ``radius_mm``.

    Every fit starts at the predicted outline centre with the model's outline radius less half a pixel
    (the contour runs through the mask's edge pixels' centres). Where ``images`` gives a request's view
    image (h, w, 3) in the mask's pixels, its outline points are first moved to the image's edge there
    (:func:`vision.ball_edge.edge_points`). The balls fitted whole (support ≥ ``whole_support``) then
    measure how far the outlines that stayed on the mask lie outside that circle (blur, the threshold;
    per view: :func:`_outline_growth`), and the others are fitted again with it: a request without an
    image with its radius grown by as much, one with an image with only its points that stayed on the
    mask moved in by as much (the points on the image's edge are on the circle already). The last fit
    (:func:`_arc_fit`) takes the partly seen balls, and with an image every ball. A fit under
    ``min_support``, or that moved more than ``max_shift_mm`` (at the ball) from the prediction, gives
    None."""
    out: list[Refit | None] = [None] * len(requests)
    if not requests:
        return out
    pred = _predicted(requests, radius_mm, max_shift_mm)
    keep, pts, moved = _round_outlines(requests, images, pred)
    if not len(keep):
        return out
    seeds, fit_r = pred.seed[keep], pred.rho[keep] - 0.5
    sharp = np.array([images is not None and images[k] is not None for k in keep.tolist()], np.bool_)
    pts, moved = _owned(requests, keep, pts, moved, pred, sharp)
    centres, support = fit_disks(pts, fit_r, seeds)
    views = [requests[k][0].name for k in keep.tolist()]
    grow = _outline_growth(
        views, [p[~m] for p, m in zip(pts, moved, strict=True)], centres, fit_r, support >= whole_support
    )
    pts = [
        _pulled(p, m, seeds[j], grow[j]) if sharp[j] else p
        for j, (p, m) in enumerate(zip(pts, moved, strict=True))
    ]
    partial = support < whole_support
    arc_r = fit_r + np.where(partial & ~sharp, grow, 0.0)  # the grown radius of the fits without an image
    part = np.flatnonzero(partial & (grow != 0.0))
    if len(part):
        c2, s2 = fit_disks([pts[j] for j in part.tolist()], arc_r[part], centres[part])
        centres[part], support[part] = c2, s2
    _arc_fits(pts, centres, arc_r, sharp, ARC_BAND_IN_PX)
    _arc_fits(pts, centres, arc_r, partial & ~sharp, ARC_BAND_OUT_PX)
    # back from the round frame, every fit at once
    c = seeds + np.linalg.solve(pred.shape[keep], (centres - seeds)[..., None])[..., 0]
    shift = c - seeds
    good = (support >= min_support) & np.isfinite(c).all(axis=1)
    good &= ~(np.hypot(shift[:, 0], shift[:, 1]) > pred.max_px[keep])
    uv = c - pred.offset[keep]
    for j in np.flatnonzero(good).tolist():
        out[int(keep[j])] = Refit(uv[j], float(support[j]), float(fit_r[j] + 0.5))
    return out


def refit_tips(
    calib: Calibration, tips: dict[str, Tip3D], det: Detections, support_tol_mm: float
) -> dict[str, Tip3D]:
    """Every tip's ball fitted again in every view whose ball mask holds it (:func:`refit_balls`, shifts
    up to half ``support_tol_mm``): the tips with their views' detections replaced by the new fits (in
    ``det``, in place: a detection no other tip uses is overwritten, else the fit is appended), views
    gained where the fit holds and views lost where it does not, never below two views (then the tip
    keeps its first detections)."""
    requests: list[tuple[View, np.ndarray, np.ndarray]] = []
    images: list[np.ndarray | None] = []
    owners: list[tuple[str, str]] = []
    for f, tip in tips.items():
        for name, view in calib.views.items():
            vd = det.views.get(name)
            if vd is None or vd.marker is None:
                continue
            requests.append((view, vd.marker, tip.position))
            images.append(vd.image)
            owners.append((f, name))
    fits = refit_balls(requests, calib.marker_radius_mm, 0.5 * support_tol_mm, images=images)
    got: dict[str, dict[str, Refit]] = {f: {} for f in tips}
    for (f, name), fit in zip(owners, fits, strict=True):
        if fit is not None:
            got[f][name] = fit
    used: dict[tuple[str, int], int] = {}
    for tip in tips.values():
        for name, k in tip.views.items():
            used[(name, k)] = used.get((name, k), 0) + 1
    out: dict[str, Tip3D] = {}
    for f, tip in tips.items():
        if len(got[f]) < 2:
            out[f] = tip
            continue
        views: dict[str, int] = {}
        for name, fit in got[f].items():
            found = det.views[name].tips
            k = tip.views.get(name)
            area = found[k].area_px if k is not None else float(np.pi * fit.radius_px**2 * fit.support)
            new = TipDetection(fit.uv, fit.support, area)
            if k is not None and used[(name, k)] == 1:
                found[k] = new
            else:
                found.append(new)
                k = len(found) - 1
            views[name] = k
        out[f] = Tip3D(f, tip.position, views, tip.disagreement_mm, tip.axes_seen)
    return out


__all__ = ["Refit", "refit_balls", "refit_tips"]
