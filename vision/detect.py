"""Per-view detection: fingertip balls and finger-body masks, behind one :class:`Detector` interface.

A detector turns a composite frame into :class:`Detections`: per view, the candidate fingertip centres
(flipped-view pixels, unlabelled: labels F1..F6 come from the hand's geometry in
:mod:`vision.transmit`) and a mask of finger-body pixels (the side boundaries are its edges). The
classical :class:`ColourDetector` thresholds colour in HSV; a learned detector (ONNX, a later issue)
only has to return the same structure.

Tip centres are sub-pixel: each ball's silhouette is a disk of known radius (orthographic views, ball of
``marker_radius_mm``), so its centre is fitted to the blob's contour with a robust fixed-radius circle
fit. That keeps the centre right when another finger or a bubble hides part of the ball, and it splits
two balls that overlap in a view (distance-transform peaks seed one fit each).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from vision.calib import Calibration, ViewCalib


@dataclass(frozen=True)
class TipDetection:
    """One fingertip ball in a view: ``uv`` (2,) flipped-view pixels, ``support`` 0..1 (share of its
    circle seen), ``area_px`` of its blob."""

    uv: np.ndarray
    support: float
    area_px: float


@dataclass
class ViewDetections:
    """What a detector found in one view. ``body`` (h, w) bool, flipped-view pixels, or None."""

    view: str
    tips: list[TipDetection]
    body: np.ndarray | None = None
    marker: np.ndarray | None = None


@dataclass
class Detections:
    """Per-view detections of one frame, with the time spent (ms) per detection stage."""

    views: dict[str, ViewDetections]
    timings_ms: dict[str, float] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


@runtime_checkable
class Detector(Protocol):
    """Turns a composite frame (H, W, 3) uint8 BGR into per-view detections for a calibration."""

    name: str

    def detect(self, frame: np.ndarray, calib: Calibration) -> Detections: ...


@dataclass(frozen=True)
class ColourThresholds:
    """HSV thresholds (OpenCV scale: H 0..179, S and V 0..255)."""

    hue_tolerance: int = 11
    marker_s_min: int = 110
    marker_v_min: int = 90
    body_s_max: int = 80
    body_v_min: int = 110


class ColourDetector:
    """Classical detection: orange balls by hue, finger bodies by low saturation and brightness."""

    name = "colour"

    def __init__(self, thresholds: ColourThresholds | None = None, body_masks: bool = True) -> None:
        self.t = thresholds or ColourThresholds()
        self.body_masks = body_masks

    def detect(self, frame: np.ndarray, calib: Calibration) -> Detections:
        t0 = time.perf_counter()
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
        r, g, b = calib.fingertip_rgb
        hue = int(cv2.cvtColor(np.uint8([[[b, g, r]]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
        lo = np.array(
            [max(0, hue - self.t.hue_tolerance), self.t.marker_s_min, self.t.marker_v_min], np.uint8
        )
        hi = np.array([min(179, hue + self.t.hue_tolerance), 255, 255], np.uint8)
        t1 = time.perf_counter()
        views: dict[str, ViewDetections] = {}
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        t_mask = t_tips = 0.0
        for name, view in calib.views.items():
            a = time.perf_counter()
            x, y, w, h = view.region
            roi = hsv[y : y + h, x : x + w]
            marker = cv2.inRange(roi, lo, hi)
            marker = cv2.morphologyEx(marker, cv2.MORPH_OPEN, kernel)
            body = None
            if self.body_masks:
                body = cv2.inRange(
                    roi,
                    np.array([0, 0, self.t.body_v_min], np.uint8),
                    np.array([179, self.t.body_s_max, 255], np.uint8),
                )
            b_ = time.perf_counter()
            radius = calib.marker_radius_mm / view.mm_per_px
            tips = [TipDetection(_to_view(view, c), s, area) for c, s, area in find_disks(marker, radius)]
            t_tips += time.perf_counter() - b_
            t_mask += b_ - a
            views[name] = ViewDetections(
                name,
                tips,
                None if body is None else _unflip(view, body > 0),
                _unflip(view, marker > 0),
            )
        timings = {"colour_ms": (t1 - t0) * 1e3, "masks_ms": t_mask * 1e3, "tips_ms": t_tips * 1e3}
        return Detections(views, timings)


def _unflip(view: ViewCalib, mask: np.ndarray) -> np.ndarray:
    """A region mask (h, w) turned into flipped-view pixels (a view of the array, no copy)."""
    if view.flip in ("horizontal", "both"):
        mask = mask[:, ::-1]
    if view.flip in ("vertical", "both"):
        mask = mask[::-1]
    return mask


def _to_view(view: ViewCalib, region_xy: np.ndarray) -> np.ndarray:
    x, y = view.region[:2]
    return view.from_composite(np.asarray(region_xy, float) + np.array([x, y], float))


def find_disks(
    mask: np.ndarray, radius: float, min_support: float = 0.25
) -> list[tuple[np.ndarray, float, float]]:
    """Disks of a known ``radius`` (px) in a binary mask (h, w) uint8: [(centre (2,) px, support, area)].

    Each connected blob is seeded at its distance-transform peaks (one per ball, so two overlapping balls
    give two seeds), then each centre is refined by a robust fixed-radius fit to the blob's contour.
    ``support`` is the share of the circle's perimeter that the contour follows.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out: list[tuple[np.ndarray, float, float]] = []
    full = np.pi * radius * radius
    for contour in contours:
        if len(contour) < 8:
            continue
        mom = cv2.moments(contour)
        area = mom["m00"]
        if area < 0.12 * full:
            continue
        x, y, w, h = cv2.boundingRect(contour)
        pts = contour.reshape(-1, 2).astype(float)
        if area <= 1.25 * full and w <= 2.3 * radius and h <= 2.3 * radius:
            seeds = [np.array([mom["m10"] / area, mom["m01"] / area])]
            merged = False
        else:
            # several balls in one blob: circles of the known radius (Hough) and distance-transform peaks
            blob = np.zeros((h + 4, w + 4), np.uint8)
            cv2.drawContours(blob, [contour - np.array([x - 2, y - 2])], -1, 255, -1)
            seeds = []
            for p in _hough_seeds(blob, radius) + _dt_seeds(blob, radius):
                if all(np.hypot(*(p - q)) > 0.4 * radius for q in seeds):  # one fit per ball, not per seed
                    seeds.append(p)
            seeds = [p + np.array([x - 2, y - 2], float) for p in seeds]
            merged = True
        fits: list[tuple[np.ndarray, float]] = []
        if (
            not merged
            and abs(area - full) < 0.06 * full
            and abs(w - 2 * radius) < 2.5
            and abs(h - 2 * radius) < 2.5
        ):
            # a whole ball: its centroid is the centre already, no fit needed
            out.append((seeds[0], 1.0, float(area)))
            continue
        for seed in seeds:
            c, support = fit_disk(pts, radius - 0.5, seed)
            if support < (min_support + 0.1 if merged else min_support):
                continue
            dup = [k for k, (c2, _) in enumerate(fits) if np.hypot(*(c - c2)) < 0.5 * radius]
            if dup:
                k = dup[0]
                if support > fits[k][1]:
                    fits[k] = (c, support)
                continue
            fits.append((c, support))
        for c, support in fits:
            out.append((c, support, float(area) / len(fits)))
    return out


def _hough_seeds(blob: np.ndarray, radius: float) -> list[np.ndarray]:
    smooth = cv2.GaussianBlur(blob, (5, 5), 1.0)
    found = cv2.HoughCircles(
        smooth,
        cv2.HOUGH_GRADIENT,
        dp=1,
        minDist=0.6 * radius,
        param1=100,
        param2=8,
        minRadius=max(1, int(radius - 2)),
        maxRadius=int(radius + 2),
    )
    if found is None:
        return []
    return [np.array(c[:2], float) for c in found[0, :8]]


def _dt_seeds(blob: np.ndarray, radius: float) -> list[np.ndarray]:
    dt = cv2.distanceTransform((blob > 0).astype(np.uint8), cv2.DIST_L2, 5)
    peaks = (dt >= cv2.dilate(dt, np.ones((5, 5), np.uint8))) & (dt >= 0.45 * radius)
    ys, xs = np.nonzero(peaks)
    order = np.argsort(-dt[ys, xs])
    seeds: list[np.ndarray] = []
    for i in order:
        p = np.array([xs[i], ys[i]], float)
        if all(np.hypot(*(p - s)) > 0.8 * radius for s in seeds):
            seeds.append(p)
        if len(seeds) >= 6:
            break
    return seeds


def fit_disk(points: np.ndarray, radius: float, seed: np.ndarray, iters: int = 5) -> tuple[np.ndarray, float]:
    """Robust centre (2,) of a circle of fixed ``radius`` through contour ``points`` (N, 2), from ``seed``.

    Gauss–Newton on ``Σ w (|p − c| − r)²`` with Tukey weights (1.5 px), so contour stretches that belong
    to an occluder or a neighbouring ball are ignored. Returns the centre and the perimeter share supported.
    """
    c = np.asarray(seed, float).copy()
    d = points - c
    near = points[np.abs(np.sqrt(np.einsum("ij,ij->i", d, d)) - radius) < max(4.0, 0.6 * radius)]
    if len(near) < 5:
        return c, 0.0
    if len(near) > 120:  # the fit needs the shape, not every contour pixel
        near = near[:: int(np.ceil(len(near) / 120))]
    band = 4.5  # 3 × the 1.5 px Tukey scale
    for _ in range(iters):
        d = near - c
        dist = np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-6)
        res = dist - radius
        u = res / band
        w = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        if w.sum() < 5:
            break
        j = d / dist[:, None]  # −∂res/∂c
        jw = j * w[:, None]
        a00, a01, a11 = jw[:, 0] @ j[:, 0], jw[:, 0] @ j[:, 1], jw[:, 1] @ j[:, 1]
        g0, g1 = jw[:, 0] @ res, jw[:, 1] @ res
        det = a00 * a11 - a01 * a01
        if abs(det) < 1e-9:
            break
        step = np.array([a11 * g0 - a01 * g1, a00 * g1 - a01 * g0]) / det
        c = c + step
        if step[0] * step[0] + step[1] * step[1] < 1e-4:
            break
    d = near - c
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    inl = d[np.abs(dist - radius) < 1.0]
    if len(inl) == 0:
        return c, 0.0
    # perimeter share: angular coverage of the inliers in 64 bins
    bins = (np.arctan2(inl[:, 1], inl[:, 0]) + np.pi) * (64 / (2 * np.pi))
    return c, float(np.count_nonzero(np.bincount(bins.astype(int) % 64, minlength=64))) / 64.0
