"""Per-view detection: fingertip balls and finger-body masks, behind one :class:`Detector` interface.

A detector turns a composite frame into :class:`Detections`: per view, the candidate fingertip centres
(flipped-view pixels, unlabelled: labels F1..F6 come from the hand's geometry in
:mod:`vision.transmit`) and a mask of finger-body pixels (the side boundaries are its edges). The
classical :class:`ColourDetector` thresholds colour in HSV; a learned detector (ONNX, a later issue)
only has to return the same structure.

Tip centres are sub-pixel: each ball's silhouette is a disk of known radius (orthographic views, ball of
``marker_radius_mm``), so its centre is fitted to the blob's contour with a robust fixed-radius circle
fit. That keeps the centre right when another finger or a bubble hides part of the ball, and it splits
two balls that overlap in a view (distance-transform peaks seed one fit each). The circle is the one
the frame's whole balls show (:func:`outline_offset`): blur and anti-aliasing put the outlines a little
outside the calibrated radius, and a partly hidden ball fitted with too small a circle has its centre
pulled toward what is seen of it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from vision.calib import Calibration, ViewCalib
from vision.kernels import apart_kernel, finish_kernel, fit_disks_kernel, spread_kernel


@dataclass(frozen=True)
class TipDetection:
    """One fingertip ball in a view: ``uv`` (2,) flipped-view pixels, ``support`` 0..1 (share of its
    circle seen), ``area_px`` of its blob."""

    uv: np.ndarray
    support: float
    area_px: float


@dataclass
class ViewDetections:
    """What a detector found in one view. ``body`` (h, w) bool, flipped-view pixels, or None; ``marker``
    (h, w) bool, the ball mask, flipped-view pixels, or None; ``image`` (h, w, 3) uint8 BGR, the view's
    region of the frame in flipped-view pixels (a view of the frame, no copy) while the frame is being
    reconstructed (the ball refit reads the balls' edges from it), None after."""

    view: str
    tips: list[TipDetection]
    body: np.ndarray | None = None
    marker: np.ndarray | None = None
    image: np.ndarray | None = None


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
        self._ranges: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    def detect(self, frame: np.ndarray, calib: Calibration) -> Detections:
        t0 = time.perf_counter()
        lo, hi = self._marker_range(calib)
        body_lo = np.array([0, 0, self.t.body_v_min], np.uint8)
        body_hi = np.array([179, self.t.body_s_max, 255], np.uint8)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        views: dict[str, ViewDetections] = {}
        cands: dict[str, DiskCandidates] = {}
        t_colour = 0.0
        for name, view in calib.views.items():
            a = time.perf_counter()
            x, y, w, h = view.region
            region = frame[y : y + h, x : x + w]
            # the ball mask as bool (what the detections hold); its bytes, 0/1, are what the blob tracing reads
            marker = np.zeros((h, w), np.bool_)
            # the body mask in flipped-view pixels, one contiguous array: the boundary stage reads it by offsets
            body = np.zeros((h, w), np.bool_) if self.body_masks else None
            # only the part of the view that holds the hand is converted and thresholded at full
            # resolution (a third to a half of it): the rest is water, black in both masks
            box, mbox = self._content_boxes(region, lo, hi)
            if box is not None:
                x0, y0, x1, y1 = box
                roi = cv2.cvtColor(region[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
                t_colour += time.perf_counter() - a
                if mbox is not None:
                    # the balls are a small part of the hand: their mask only where the coarse pass saw them
                    mx0, my0, mx1, my1 = mbox
                    balls = roi[my0 - y0 : my1 - y0, mx0 - x0 : mx1 - x0]
                    opened = cv2.morphologyEx(cv2.inRange(balls, lo, hi), cv2.MORPH_OPEN, kernel)
                    np.greater(opened, 0, out=marker[my0:my1, mx0:mx1])
                if body is not None:
                    # the box's part only, flipped, into the box's place in the flipped view
                    fx0, fx1 = (w - x1, w - x0) if view.flip in ("horizontal", "both") else (x0, x1)
                    fy0, fy1 = (h - y1, h - y0) if view.flip in ("vertical", "both") else (y0, y1)
                    np.greater(_flip(view, cv2.inRange(roi, body_lo, body_hi)), 0, out=body[fy0:fy1, fx0:fx1])
            cands[name] = disk_candidates(
                marker.view(np.uint8),
                calib.marker_radius_mm / view.mm_per_px,
                mbox or (0, 0, 1, 1),
                ball_radius_range(view, calib),
            )
            views[name] = ViewDetections(name, [], body, _unflip(view, marker), _unflip(view, region))
        t1 = time.perf_counter()
        _fit_tips(cands, views, calib)
        t2 = time.perf_counter()
        timings = {
            "colour_ms": t_colour * 1e3,
            "masks_ms": (t1 - t0 - t_colour) * 1e3,
            "tips_ms": (t2 - t1) * 1e3,
        }
        return Detections(views, timings)

    #: sampling step (px) of the coarse pass that finds the hand in a view, and the margin (px) kept
    #: around what it finds: a region it can miss is under a step wide, a part of the hand it finds is
    #: within a step of a sample that shows it
    BOX_STEP = 4
    BOX_MARGIN = 8

    def _content_boxes(
        self, region: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[tuple[int, int, int, int] | None, tuple[int, int, int, int] | None]:
        """The boxes (x0, y0, x1, y1) of a view region (h, w, 3) BGR that hold every ball and body pixel,
        and every ball pixel, from every ``BOX_STEP``-th pixel thresholded a little wider than the masks;
        None where empty. The second lies within the first."""
        h, w = region.shape[:2]
        step = self.BOX_STEP
        sw, sh = max(1, w // step), max(1, h // step)
        small = cv2.cvtColor(cv2.resize(region, (sw, sh), interpolation=cv2.INTER_NEAREST), cv2.COLOR_BGR2HSV)
        t = self.t
        wide_lo = np.array(
            [max(0, int(lo[0]) - 4), max(0, int(lo[1]) - 20), max(0, int(lo[2]) - 20)], np.uint8
        )
        wide_hi = np.array([min(179, int(hi[0]) + 4), 255, 255], np.uint8)
        balls = cv2.inRange(small, wide_lo, wide_hi)
        found = balls | cv2.inRange(
            small,
            np.array([0, 0, max(0, t.body_v_min - 20)], np.uint8),
            np.array([179, min(255, t.body_s_max + 20), 255], np.uint8),
        )
        fx, fy = w / sw, h / sh  # the nearest-neighbour sampling's step each way (px)
        m = self.BOX_MARGIN

        def box_of(mask: np.ndarray) -> tuple[int, int, int, int] | None:
            bx, by, bw, bh = cv2.boundingRect(mask)  # of the mask's set pixels; empty: zero size
            if bw == 0:
                return None
            x0 = max(0, int(bx * fx) - m - step)
            y0 = max(0, int(by * fy) - m - step)
            x1 = min(w, int(np.ceil((bx + bw) * fx)) + m + step)
            y1 = min(h, int(np.ceil((by + bh) * fy)) + m + step)
            return x0, y0, x1, y1

        return box_of(found), box_of(balls)

    def _marker_range(self, calib: Calibration) -> tuple[np.ndarray, np.ndarray]:
        """The HSV range (lo, hi) (3,) uint8 of the calibration's fingertip colour."""
        key = tuple(calib.fingertip_rgb)
        if key not in self._ranges:
            r, g, b = key
            hue = int(cv2.cvtColor(np.uint8([[[b, g, r]]]), cv2.COLOR_BGR2HSV)[0, 0, 0])
            tol = self.t.hue_tolerance
            self._ranges[key] = (
                np.array([max(0, hue - tol), self.t.marker_s_min, self.t.marker_v_min], np.uint8),
                np.array([min(179, hue + tol), 255, 255], np.uint8),
            )
        return self._ranges[key]


def _fit_tips(cands: dict[str, DiskCandidates], views: dict[str, ViewDetections], calib: Calibration) -> None:
    """The tip fits of all views at once (each seed with its view's radius), the partly seen balls refitted
    with the frame's outline offset, and each view's tips set in ``views``."""
    contours: list[np.ndarray] = []
    owners: list[np.ndarray] = []
    seeds: list[np.ndarray] = []
    radii: list[float] = []
    for c in cands.values():
        cs, ow, sd = c.fit_arrays()
        owners.append(ow + len(contours))
        contours += cs
        seeds.append(sd)
        radii += c.seed_radii()
    fit_r = np.array(radii) - 0.5
    owner = np.concatenate([np.zeros(0, np.intp), *owners])
    centres, supports = fit_disks_shared(contours, owner, fit_r, np.concatenate([np.zeros((0, 2)), *seeds]))
    # the whole balls of the frame (taken at their centroids) tell where its outlines really lie:
    # their outline's area is a circle's of the outline's radius (see outline_offset)
    whole = [
        np.sqrt(o[2] / np.pi) - (c.radius - 0.5)
        for c in cands.values()
        for o in c.order
        if not isinstance(o, int) and not c.blob_radii  # a ball of the view's one radius
    ]
    offset = median_offset(whole)
    if offset:  # (refit_partial does nothing without an offset: the per-seed list only when needed)
        refit_partial([contours[o] for o in owner.tolist()], centres, supports, fit_r, offset)
    k = 0
    for name, c in cands.items():
        n = c.n_seeds
        disks = finish_disks(c, centres[k : k + n], supports[k : k + n])
        if disks:
            uv = _to_view(calib.views[name], np.array([d[0] for d in disks]))  # (n, 2), one conversion
            views[name].tips = [TipDetection(uv[j], sp, area) for j, (_, sp, area) in enumerate(disks)]
        k += n


def _flip(view: ViewCalib, mask: np.ndarray) -> np.ndarray:
    """A region mask (h, w) turned into flipped-view pixels as a new contiguous array."""
    code = {"horizontal": 1, "vertical": 0, "both": -1}.get(view.flip)
    return mask if code is None else cv2.flip(mask, code)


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


@dataclass
class DiskCandidates:
    """The blobs of one mask before their fits (:func:`disk_candidates`): ``order`` per kept blob either
    its finished disk (a whole ball) or its index into ``blobs``; ``blobs`` (contour points (N, 2), area,
    several balls?, seeds (k, 2) px)."""

    radius: float
    order: list[tuple[np.ndarray, float, float] | int]
    blobs: list[tuple[np.ndarray, float, bool, list[np.ndarray]]]
    #: each blob's ball radius (px), where the view's balls differ in size (a pinhole view: the radius
    #: changes with depth), a list of one per seed for a blob of several balls; empty: ``radius`` for
    #: every blob
    blob_radii: list[float | list[float]] = field(default_factory=list)

    def fit_inputs(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """One (contour points, seed) per seed, in order, for :func:`fit_disks`."""
        pts = [b[0] for b in self.blobs for _ in b[3]]
        return pts, [s for b in self.blobs for s in b[3]]

    def fit_arrays(self) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """:meth:`fit_inputs` for :func:`fit_disks_shared`: each blob's contour points (N_b, 2) once, the
        blob of each seed (S,) and the seeds (S, 2) px, in the same order."""
        owner = np.repeat(np.arange(len(self.blobs)), [len(b[3]) for b in self.blobs])
        seeds = [np.asarray(b[3], float).reshape(-1, 2) for b in self.blobs]
        return [b[0] for b in self.blobs], owner, np.concatenate(seeds) if seeds else np.zeros((0, 2))

    def seed_radii(self) -> list[float]:
        """The ball radius (px) of each seed, in the order of :meth:`fit_inputs` (a blob's radius, or for a
        blob of several balls of differing sizes, one per seed)."""
        radii = self.blob_radii or [self.radius] * len(self.blobs)
        out: list[float] = []
        for b, r in zip(self.blobs, radii, strict=True):
            out += list(r) if isinstance(r, list) else [r] * len(b[3])
        return out

    @property
    def n_seeds(self) -> int:
        return sum(len(b[3]) for b in self.blobs)


def find_disks(
    mask: np.ndarray, radius: float, min_support: float = 0.25
) -> list[tuple[np.ndarray, float, float]]:
    """Disks of a known ``radius`` (px) in a binary mask (h, w) uint8: [(centre (2,) px, support, area)].

    Each connected blob is seeded at its distance-transform peaks (one per ball, so two overlapping balls
    give two seeds), then each centre is refined by a robust fixed-radius fit to the blob's contour.
    ``support`` is the share of the circle's perimeter that the contour follows.
    """
    cands = disk_candidates(mask, radius)
    pts, seeds = cands.fit_inputs()
    centres, supports = fit_disks(pts, radius - 0.5, np.array(seeds).reshape(-1, 2))
    return finish_disks(cands, centres, supports, min_support)


def looks_whole(
    area: float | np.ndarray,
    width: float | np.ndarray,
    height: float | np.ndarray,
    radius: float | np.ndarray,
) -> bool | np.ndarray:
    """Whether an outline of ``area`` (px², the polygon through its pixels' centres) and box ``width`` ×
    ``height`` (px) is a whole ball's of ``radius`` (px): its area within 6 % of the circle's and its
    box within 2.5 px of the diameter. Elementwise on arrays (NaN: False)."""
    full = np.pi * radius * radius
    return (
        (np.abs(area - full) < 0.06 * full)
        & (np.abs(width - 2 * radius) < 2.5)
        & (np.abs(height - 2 * radius) < 2.5)
    )


#: How far (mm) from the hand frame's origin a fingertip ball's centre can be: bounds the depths, and so
#: the radii, of the balls in a pinhole view (the tips of 300 random reachable poses reach 173 mm).
TIP_REACH_MM = 180.0


def ball_radius_range(view, calib) -> tuple[float, float] | None:
    """The range (lo, hi) px of a fingertip ball's radius in a pinhole view: the ball's radius over the
    view's scale at the nearest and farthest depth a tip can have (:data:`TIP_REACH_MM` along the view's
    axis from the origin); None for an orthographic view (one radius)."""
    if view.model != "pinhole":
        return None
    ends = np.array([-view.look, view.look]) * TIP_REACH_MM
    scale = view.mm_per_px_at(ends)
    r = calib.marker_radius_mm / scale
    return float(r.min()) - 0.5, float(r.max()) + 0.5


def blob_radius(area: float, width: int, height: int, radius_range: tuple[float, float]) -> float:
    """The ball radius (px) of a one-ball blob where balls differ in size (``radius_range`` (lo, hi) px):
    a whole ball's from its area (the outline through its pixels' centres encloses about π (r − ½)²), a
    cap's from its wider side (a cap of half its disc or more spans the whole diameter), within the
    range."""
    lo, hi = radius_range
    # Python floats (min/max for np.clip, math.sqrt for np.sqrt: the same IEEE operations) for speed
    r_area = min(max(math.sqrt(area / math.pi) + 0.5, lo), hi)
    if _looks_whole_one(area, width, height, r_area):
        return r_area
    return float(min(max(0.5 * max(width, height), lo), hi))


def _looks_whole_one(area: float, width: float, height: float, radius: float) -> bool:
    """:func:`looks_whole` of one outline, in Python floats (a tenth of numpy's cost on scalars; the same
    arithmetic)."""
    full = math.pi * radius * radius
    return abs(area - full) < 0.06 * full and abs(width - 2 * radius) < 2.5 and abs(height - 2 * radius) < 2.5


def _round_or_small(contour: np.ndarray, mom: dict, w: int, h: int, r: float) -> bool:
    """Whether a blob (its contour (N, 1, 2), moments, box ``w`` × ``h`` px) is one ball of radius ``r``
    (px): its outline within 2 px of a circle about its centroid, or its box under 1.6 radii across one
    way (a cap: cut on one side, the ball's width the other)."""
    if min(w, h) < 1.6 * r:
        return True
    c = np.array([mom["m10"], mom["m01"]]) / mom["m00"]
    # the spread of the outline's distances from the centroid, compiled (the same hypot, max and min)
    return spread_kernel(np.ascontiguousarray(contour, np.int32).reshape(-1, 1, 2), c[0], c[1]) < 2.0 * 2.0


def _several_balls(
    contour: np.ndarray, box: tuple[int, int, int, int], radius: float, radius_range: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """A blob of several balls (its contour (N, 1, 2), box (x, y, w, h) px): its outline points (N, 2)
    and the starts (k, 2) px of one fit per ball with each one's radius (px).

    Circles of the known radius (Hough) and distance-transform peaks; where balls differ in size
    (``radius_range`` (lo, hi) px wider than one radius), circles within the range and each seed with
    its own radius (the Hough circle's, or the distance to the blob's edge at a peak: a ball's radius
    where it shows whole)."""
    x, y, w, h = box
    lo, hi = radius_range
    blob = np.zeros((h + 4, w + 4), np.uint8)
    cv2.drawContours(blob, [contour - np.array([x - 2, y - 2])], -1, 255, -1)
    found = _hough_seeds(blob, radius, radius_range) + _dt_seeds(blob, radius, radius_range)
    cand = np.array([p for p, _ in found], float).reshape(-1, 2)
    # one fit per ball, not per seed: a candidate within 0.4 of the least radius of one kept is dropped
    kept = apart_kernel(cand[:, 0], cand[:, 1], 0.4 * lo, len(found)).tolist()
    seeds = cand[kept]
    seed_r = [float(min(max(found[i][1], lo), hi)) for i in kept]
    if MERGED_CAP_SEEDS:
        # a ball behind another shows as a cap of the same colour: starts around each seed as well, (k·12, 2)
        extra = seeds[:, None] + np.array(seed_r)[:, None, None] * _CAP_RING
        seeds = np.concatenate([seeds, extra.reshape(-1, 2)])
        seed_r = seed_r + [r for r in seed_r for _ in range(len(_CAP_RING))]
    shift = np.array([x - 2, y - 2], float)
    return contour.reshape(-1, 2).astype(float), seeds + shift, seed_r


def disk_candidates(
    mask: np.ndarray,
    radius: float,
    box: tuple[int, int, int, int] | None = None,
    radius_range: tuple[float, float] | None = None,
) -> DiskCandidates:
    """The first half of :func:`find_disks`: blobs, the whole balls among them, seeds for the rest.
    ``box`` (x0, y0, x1, y1), when given, holds every pixel of the mask that is set. ``radius_range``
    (lo, hi) px: the balls' radii differ within it (a pinhole view's, with depth), each one-ball blob is
    fitted with its own (:func:`blob_radius`); None: every ball is ``radius``."""
    if box is None:
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    else:  # the same contours, traced in the box only
        x0, y0, x1, y1 = box
        contours, _ = cv2.findContours(
            mask[y0:y1, x0:x1], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0, y0)
        )
    lo, hi = radius_range if radius_range is not None else (radius, radius)
    out = DiskCandidates(radius, [], [])
    radii: list[float] = []
    for contour in contours:
        if len(contour) < 8:
            continue
        mom = cv2.moments(contour)
        area = mom["m00"]
        if area < 0.12 * np.pi * lo * lo:
            continue
        x, y, w, h = cv2.boundingRect(contour)
        single = area <= 1.25 * np.pi * hi * hi and w <= 2.3 * hi and h <= 2.3 * hi
        r = radius if radius_range is None or not single else blob_radius(area, w, h, radius_range)
        if single and radius_range is not None:
            # where balls differ in size, two that overlap much can pass for one larger ball or a cap: a
            # whole ball's outline is round about its centroid, and a blob whose outline is not and
            # that spans more than a ball across both ways is fitted as several
            single = _round_or_small(contour, mom, w, h, r)
        if single:
            seed = np.array([mom["m10"] / area, mom["m01"] / area])
            if _looks_whole_one(area, w, h, r):
                # a whole ball: its centroid is the centre already, no fit needed
                out.order.append((seed, 1.0, float(area)))
                continue
            out.order.append(len(out.blobs))
            points = contour.reshape(-1, 2).astype(float)
            # the centroid, then the cap seeds around it (cap_seeds's, in one broadcast), (13, 2)
            out.blobs.append((points, float(area), False, np.concatenate([seed[None], seed + r * _CAP_RING])))
            radii.append(r)
            continue
        points, seeds, seed_r = _several_balls(contour, (x, y, w, h), radius, (lo, hi))
        out.order.append(len(out.blobs))
        out.blobs.append((points, float(area), True, seeds))
        radii.append(seed_r if radius_range is not None else radius)
    if radius_range is not None:
        out.blob_radii = radii
    return out


#: Where :func:`cap_seeds` starts extra fits around a partly seen ball's centroid: offsets in radii, and
#: directions (evenly spread).
CAP_SEED_OFFSETS = (0.45, 0.8)
CAP_SEED_DIRECTIONS = 6
MERGED_CAP_SEEDS = True
_CAP_ANGLES = np.linspace(0.0, 2.0 * np.pi, CAP_SEED_DIRECTIONS, endpoint=False)
#: the offsets (in radii) of every cap seed from the centroid (len(offsets)·directions, 2), made once
_CAP_RING = np.concatenate(
    [f * np.stack([np.cos(_CAP_ANGLES), np.sin(_CAP_ANGLES)], axis=1) for f in CAP_SEED_OFFSETS]
)


def cap_seeds(centroid: np.ndarray, radius: float) -> list[np.ndarray]:
    """Extra starting centres (2,) px for the fixed-radius fit of a partly seen ball.

    A ball its own finger or a neighbour covers shows as a cap: its centroid lies well inside the visible
    part (3 mm, about 0.4 radii, for a cap of 55–60 % of the disc, 0.6 radii at 30 %), and a fit started
    there can settle on the cut edge instead of the arc. Fits started around it, at
    :data:`CAP_SEED_OFFSETS` radii in :data:`CAP_SEED_DIRECTIONS` directions, include one near the true
    centre; the blob keeps the fit that follows most of its circle (:func:`finish_disks`)."""
    return list(np.asarray(centroid, float) + radius * _CAP_RING)


def finish_disks(
    cands: DiskCandidates, centres: np.ndarray, supports: np.ndarray, min_support: float = 0.25
) -> list[tuple[np.ndarray, float, float]]:
    """The second half of :func:`find_disks`: the fitted seeds (``centres`` (S, 2), ``supports`` (S,), in
    the order of :meth:`DiskCandidates.fit_inputs`) kept, one per ball, in the blobs' order."""
    sizes = [len(b[3]) for b in cands.blobs]
    bounds = np.zeros(len(sizes) + 1, np.intp)
    np.cumsum(sizes, out=bounds[1:])
    merged = np.array([b[2] for b in cands.blobs], np.bool_)
    idx, counts = finish_kernel(
        np.ascontiguousarray(centres, float).reshape(-1, 2),
        np.ascontiguousarray(supports, float),
        bounds,
        merged,
        float(cands.radius),
        float(min_support),
    )
    sp = supports[idx].tolist()
    found: list[list[tuple[np.ndarray, float, float]]] = []
    k = 0
    for (_, area, _, _), n in zip(cands.blobs, counts.tolist(), strict=True):
        found.append([(centres[i], sp[k + j], area / n) for j, i in enumerate(idx[k : k + n].tolist())])
        k += n
    out: list[tuple[np.ndarray, float, float]] = []
    for o in cands.order:
        if isinstance(o, int):
            out.extend(found[o])
        else:
            out.append(o)
    return out


def _hough_seeds(
    blob: np.ndarray, radius: float, radius_range: tuple[float, float] | None = None
) -> list[tuple[np.ndarray, float]]:
    """Circles (centre (2,) px, radius px) in a blob image: of ``radius`` ± 2 px, or within
    ``radius_range`` (lo, hi) px."""
    lo, hi = radius_range if radius_range is not None else (radius, radius)
    smooth = cv2.GaussianBlur(blob, (5, 5), 1.0)
    found = cv2.HoughCircles(
        smooth,
        cv2.HOUGH_GRADIENT,
        dp=1,
        minDist=0.6 * lo,
        param1=100,
        param2=8,
        minRadius=max(1, int(lo - 2)),
        maxRadius=int(hi + 2),
    )
    if found is None:
        return []
    return [(np.array(c[:2], float), float(c[2])) for c in found[0, :8]]


#: the 5 × 5 neighbourhood of a distance-transform peak (:func:`_dt_seeds`), made once
_SQUARE_5 = np.ones((5, 5), np.uint8)


def _dt_seeds(
    blob: np.ndarray, radius: float, radius_range: tuple[float, float] | None = None
) -> list[tuple[np.ndarray, float]]:
    """The distance-transform peaks (centre (2,) px, distance to the edge px) of a blob image, at least
    0.45 of the least radius deep and 0.8 of it apart, deepest first, at most six."""
    lo = radius_range[0] if radius_range is not None else radius
    dt = cv2.distanceTransform(blob, cv2.DIST_L2, 5)  # the blob is 0/255: non-zero is foreground
    peaks = (dt >= cv2.dilate(dt, _SQUARE_5)) & (dt >= 0.45 * lo)
    ys, xs = np.nonzero(peaks)
    depth = dt[ys, xs]
    order = np.argsort(-depth)
    px, py = xs[order].astype(float), ys[order].astype(float)
    kept = apart_kernel(px, py, 0.8 * lo, 6).tolist()
    return [(np.array([px[i], py[i]]), float(depth[order[i]])) for i in kept]


def fit_disk(points: np.ndarray, radius: float, seed: np.ndarray, iters: int = 5) -> tuple[np.ndarray, float]:
    """Robust centre (2,) of a circle of fixed ``radius`` through contour ``points`` (N, 2), from ``seed``.

    Gauss–Newton on ``Σ w (|p − c| − r)²`` with Tukey weights (1.5 px), so contour stretches that belong
    to an occluder or a neighbouring ball are ignored. Returns the centre and the perimeter share supported.
    """
    c, support = fit_disks([points], radius, np.asarray(seed, float).reshape(1, 2), iters)
    return c[0], float(support[0])


def fit_disks(
    points: list[np.ndarray], radius: float | np.ndarray, seeds: np.ndarray, iters: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_disk` for many seeds at once: seed ``k`` of ``seeds`` (S, 2) is fitted to the contour
    ``points[k]`` (N_k, 2) with a circle of ``radius`` (px; one for all, or (S,) one per seed). Returns
    the centres (S, 2) and the perimeter shares supported (S,).

    Per seed: the contour points within max(4, 0.6 r) px of the seed's circle take part (every k-th of
    them, at most about 120: the fit needs the shape, not every pixel); Gauss–Newton steps with Tukey
    weights (scale 1.5 px) until a step is under 0.01 px; a seed with fewer than 5 such points keeps its
    place and support 0. The support is the share of 64 angular bins holding a point within 1 px of the
    fitted circle. The loops run compiled (:func:`vision.kernels.fit_disks_kernel`).
    """
    # each contour once, however many seeds are fitted to it (a blob's seeds share its outline)
    first: dict[int, int] = {}
    parts: list[np.ndarray] = []
    for p in points:
        if id(p) not in first:
            first[id(p)] = len(parts)
            parts.append(p)
    which = np.array([first[id(p)] for p in points], np.intp)
    return fit_disks_shared(parts, which, radius, seeds, iters)


def fit_disks_shared(
    contours: list[np.ndarray],
    owner: np.ndarray,
    radius: float | np.ndarray,
    seeds: np.ndarray,
    iters: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_disks` with each contour given once: seed ``k`` of ``seeds`` (S, 2) is fitted to
    ``contours[owner[k]]`` (N, 2) px. Returns the centres (S, 2) and the supports (S,)."""
    s = len(seeds)
    c = np.array(seeds, float).reshape(s, 2)
    if s == 0:
        return c, np.zeros(0)
    radii = np.array(np.broadcast_to(np.asarray(radius, float), (s,)))
    parts = [np.asarray(p, float).reshape(-1, 2) for p in contours]
    sizes = np.array([len(q) for q in parts], np.intp)
    ends = np.cumsum(sizes)
    stacked = np.concatenate(parts) if ends[-1] else np.zeros((0, 2))
    which = np.asarray(owner, np.intp)
    return fit_disks_kernel(stacked, (ends - sizes)[which], ends[which], radii, c, iters)


def outline_offset(
    points: list[np.ndarray],
    centres: np.ndarray,
    radius: np.ndarray,
    support: np.ndarray,
    min_support: float = 0.9,
    min_balls: int = 3,
    limit_px: float = 1.5,
) -> float:
    """How far (px) this frame's ball outlines lie outside the circles they were fitted with: the median,
    over the fits that found most of their circle (``support`` ≥ ``min_support``: whole balls), of the
    mean distance from the centre of the outline points within 1.5 px of the circle, minus its
    ``radius``; 0 with fewer than ``min_balls`` such fits. ``points`` (N_k, 2), ``centres`` (S, 2),
    ``radius`` and ``support`` (S,) as :func:`fit_disks` took and gave them; clipped to ±``limit_px``.

    A ball's outline sits where its mask's threshold meets the image's blur and the drawing's
    anti-aliasing, not at the calibration's radius less half a pixel: on the simulated rig it lies
    0.7 px (the learned detector's outlines) to 0.8 px (the colour detector's) further out, and a
    half-hidden ball fitted with too small a circle has its centre pulled toward its visible part. The centre of a whole ball does not depend on the radius it is fitted
    with, so the whole balls of the frame measure the outline's radius for the partial ones.
    """
    whole = np.flatnonzero(np.asarray(support) >= min_support)
    if len(whole) < min_balls:
        return 0.0
    # all the whole balls' outline points at once: each point's distance from its own ball's centre
    sizes = np.array([len(points[k]) for k in whole.tolist()])
    if sizes.sum() == 0:
        return 0.0
    p = np.concatenate([np.asarray(points[k], float).reshape(-1, 2) for k in whole.tolist()])
    owner = np.repeat(np.arange(len(whole)), sizes)
    rad = np.asarray(radius, float)[whole][owner]
    d = np.hypot(*(p - centres[whole][owner]).T)
    near = np.abs(d - rad) < 1.5
    n_near = np.bincount(owner, weights=near, minlength=len(whole))
    mean = np.bincount(owner, weights=np.where(near, d - rad, 0.0), minlength=len(whole)) / np.maximum(
        n_near, 1
    )
    offsets = mean[n_near >= 8].tolist()
    return median_offset(offsets, min_balls, limit_px)


def median_offset(offsets: list[float], min_balls: int = 3, limit_px: float = 1.5) -> float:
    """The median of the whole balls' outline offsets (px), clipped to ±``limit_px``; 0 with fewer than
    ``min_balls`` of them (too few to trust: the calibration's radius less half a pixel stands)."""
    if len(offsets) < min_balls:
        return 0.0
    return float(np.clip(np.median(offsets), -limit_px, limit_px))


def refit_partial(
    points: list[np.ndarray],
    centres: np.ndarray,
    support: np.ndarray,
    radius: np.ndarray,
    offset: float,
    whole_support: float = 0.9,
    max_drop: float = 0.05,
) -> None:
    """Fit the partly seen balls again with their circle ``offset`` px larger (the outline's radius the
    whole balls show, :func:`outline_offset`), in place: ``centres`` (S, 2) and ``support`` (S,) from
    :func:`fit_disks` over ``points`` with ``radius`` (S,). A new fit is kept only where its support is
    no more than ``max_drop`` below the old one's and it stayed within half a radius: in a blob of
    several balls, or where a ball's outline meets its occluder, a larger circle can slip onto the
    neighbour or lose its arc, and a ball found is worth more than a few hundredths of a pixel.
    """
    if not offset:
        return
    part = np.flatnonzero((support < whole_support) & np.all(np.isfinite(centres), axis=1))
    if len(part) == 0:
        return
    c2, s2 = fit_disks([points[j] for j in part.tolist()], radius[part] + offset, centres[part])
    keep = (
        (s2 >= support[part] - max_drop)
        & np.all(np.isfinite(c2), axis=1)
        & (np.hypot(*(c2 - centres[part]).T) < 0.5 * radius[part])
    )
    centres[part[keep]], support[part[keep]] = c2[keep], s2[keep]
