"""Each triangulated fingertip's ball fitted again in every view with the outline the model projects there.

The first fits (:mod:`vision.detect`) know no depth: in a pinhole view a ball's radius changes with its
distance (0.86–1.30 times the view's radius at the hand's origin on the simulated rig), so a cap (a ball
partly covered by its own finger or a neighbour) or a ball touching another in its blob is fitted with a
guessed radius, and its centre slides along the cut. Once the views agree on a tip's 3D position ``P``,
each view knows where and how large that ball's outline is: the ball's tangent cone from the view's camera
centre meets the sphere in a circle, and that circle projected through the view's model (lens distortion
included) is the outline (:func:`projected_outline`). Its mean radius ``r`` and the offset of its centre
from ``project(P)`` (the silhouette of an off-axis sphere is an ellipse whose centre lies a little farther
out than the centre's projection) follow, and each view's contour of the ball mask near the prediction is
fitted with that fixed outline (made round by the linear map of :func:`projected_outline`, then
:func:`vision.detect.fit_disks`, robust: the cut edge is not on the circle), from the predicted centre. The offset taken off the fitted centre gives the pixel of ``P`` that the
triangulation's refinement uses.

A view that had not supported the tip (its blob merged with another ball's, its cap too small for the
first fit's guessed radius) supports it now if the fit follows enough of the circle near the prediction.
Orthographic views have one radius and no offset, and go through the same steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vision.calib import Calibration, View
from vision.detect import Detections, TipDetection, fit_disks, median_offset
from vision.transmit import Tip3D

#: points of the tangent circle projected to measure a ball's outline
OUTLINE_POINTS = 16


def projected_outline(view: View, centre: np.ndarray, radius_mm: float) -> tuple[np.ndarray, np.ndarray, float]:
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
    if view.model != "pinhole":
        return np.zeros((n, 2)), np.broadcast_to(np.eye(2), (n, 2, 2)).copy(), r / view.mm_per_px_at(p)
    los = p - view.center
    d2 = np.einsum("ij,ij->i", los, los)
    k = r * r / d2
    ring_c = view.center + los * (1.0 - k)[:, None]
    ring_r = r * np.sqrt(np.maximum(1.0 - k, 0.0))
    axis = los / np.sqrt(d2)[:, None]
    helper = np.where((np.abs(axis[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    ring = ring_c[:, None] + ring_r[:, None, None] * (
        np.cos(_RING)[None, :, None] * e1[:, None] + np.sin(_RING)[None, :, None] * e2[:, None]
    )  # (N, M, 3)
    uv = view.project(np.concatenate([ring.reshape(-1, 3), p]))
    outline, at = uv[: n * len(_RING)].reshape(n, len(_RING), 2), uv[n * len(_RING) :]
    mid = outline.mean(axis=1)
    q = outline - mid[:, None]
    cov = np.einsum("nmi,nmj->nij", q, q) / len(_RING)
    good = np.all(np.isfinite(cov), axis=(1, 2))
    cov[~good] = np.eye(2)
    w, vec = np.linalg.eigh(cov)
    semi = np.sqrt(2.0 * np.maximum(w, 1e-12))  # (N, 2)
    rho = np.sqrt(semi[:, 0] * semi[:, 1])
    shape = np.einsum("nij,nj,nkj->nik", vec, rho[:, None] / semi, vec)
    rho[~good] = np.nan
    return mid - at, shape, rho


_RING = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)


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
    x0, y0 = int(max(0, np.floor(uv[0] - reach))), int(max(0, np.floor(uv[1] - reach)))
    x1, y1 = int(min(w, np.ceil(uv[0] + reach) + 1)), int(min(h, np.ceil(uv[1] + reach) + 1))
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    crop = np.ascontiguousarray(mask[y0:y1, x0:x1], dtype=np.uint8)
    if not crop.any():
        return None
    # a 1-px frame of zeros: a blob cut by the box still gives a closed outline, whose stretch along the
    # box's edge is off the circle and weighs nothing in the robust fit
    padded = cv2.copyMakeBorder(crop, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    contours, _ = cv2.findContours(padded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0 - 1, y0 - 1))
    pts = [c.reshape(-1, 2) for c in contours if len(c) >= 5]
    if not pts:
        return None
    p = np.concatenate(pts).astype(float)
    # the stretches along the box's (or the view's) edge are where the box cut a blob, not an outline
    inside = (p[:, 0] > x0) & (p[:, 0] < x1 - 1) & (p[:, 1] > y0) & (p[:, 1] < y1 - 1)
    return p[inside]


def _outline_growth(
    views: list[str], pts: list[np.ndarray], centres: np.ndarray, radius: np.ndarray, whole: np.ndarray
) -> np.ndarray:
    """How far (px) each fit's outline lies outside its circle, (S,): the mean over its view's whole
    balls of their outline points' distance from the centre less the radius, or where its view has none,
    the median over the frame's (:func:`vision.detect.median_offset`: three or more, else 0). Per view:
    each mirror path has its own light and contrast, and the mask's threshold meets each view's blurred
    edges at its own place (0.5–1.2 px inside the model's outline on the simulated rig)."""
    per_view: dict[str, list[float]] = {}
    for j in np.flatnonzero(whole).tolist():
        dist = np.hypot(*(pts[j] - centres[j]).T)
        near = np.abs(dist - radius[j]) < 1.5
        if near.sum() >= 8:
            per_view.setdefault(views[j], []).append(float((dist[near] - radius[j]).mean()))
    frame = median_offset([d for ds in per_view.values() for d in ds])
    mean = {v: float(np.clip(np.mean(ds), -1.5, 1.5)) for v, ds in per_view.items()}
    return np.array([mean.get(v, frame) for v in views])


def refit_balls(
    requests: list[tuple[View, np.ndarray, np.ndarray]],
    radius_mm: float,
    max_shift_mm: float = 1.0,
    min_support: float = 0.3,
    whole_support: float = 0.9,
) -> list[Refit | None]:
    """Fit each requested ball again (:mod:`this module <vision.ball_refit>`): ``requests`` [(view, ball
    mask (h, w) bool in flipped-view px, ball centre (3,) mm hand frame)], the balls' ``radius_mm``.

    Every fit starts at the predicted outline centre with the model's outline radius less half a pixel
    (the contour runs through the mask's edge pixels' centres); the balls fitted whole (support ≥
    ``whole_support``) then measure how far this frame's outlines lie outside that circle (blur, the
    threshold), and the others are fitted again with
    it (per view: :func:`_outline_growth`). A fit under ``min_support``, or that moved more than ``max_shift_mm`` (at the ball) from the
    prediction, gives None."""
    preds, pts, seeds, radii, keep = [], [], [], [], []
    for k, (view, mask, centre) in enumerate(requests):
        offset, shape, r = projected_outline(view, centre, radius_mm)
        seed = view.project(np.asarray(centre, float)) + offset
        if not np.all(np.isfinite(seed)):
            continue
        p = _contour_points(mask, seed, 1.5 * r + 3.0)
        if p is None or len(p) < 8:
            continue
        preds.append((offset, shape, seed, max_shift_mm / float(view.mm_per_px_at(centre))))
        pts.append(seed + (p - seed) @ shape)  # the outline made round about the predicted centre
        seeds.append(seed)
        radii.append(r - 0.5)
        keep.append(k)
    out: list[Refit | None] = [None] * len(requests)
    if not keep:
        return out
    fit_r = np.array(radii)
    centres, support = fit_disks(pts, fit_r, np.array(seeds))
    grow = _outline_growth([requests[k][0].name for k in keep], pts, centres, fit_r, support >= whole_support)
    part = np.flatnonzero((support < whole_support) & (grow != 0.0))
    if len(part):
        c2, s2 = fit_disks([pts[j] for j in part.tolist()], fit_r[part] + grow[part], centres[part])
        centres[part], support[part] = c2, s2
    for j, k in enumerate(keep):
        offset, shape, seed, max_px = preds[j]
        c = seed + np.linalg.solve(shape, centres[j] - seed)  # back from the round frame
        if support[j] < min_support or not np.all(np.isfinite(c)) or np.hypot(*(c - seed)) > max_px:
            continue
        out[k] = Refit(c - offset, float(support[j]), float(radii[j] + 0.5))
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
    owners: list[tuple[str, str]] = []
    for f, tip in tips.items():
        for name, view in calib.views.items():
            vd = det.views.get(name)
            if vd is None or vd.marker is None:
                continue
            requests.append((view, vd.marker, tip.position))
            owners.append((f, name))
    fits = refit_balls(requests, calib.marker_radius_mm, 0.5 * support_tol_mm)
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


__all__ = ["Refit", "projected_outline", "refit_balls", "refit_tips"]
