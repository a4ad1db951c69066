"""The learned detector: fingertip keypoints (fingertips.onnx) and finger segmentation (boundary.onnx).

It satisfies :class:`vision.detect.Detector`, so the :class:`~vision.reconstruct.Reconstructor` runs it
exactly as it runs the colour detector. Per frame, all views go through each model as one batch:

1. every view is cut from the frame with its mirror undone and area-resized to the models' input
   (:mod:`vision.learned.preprocess`, the same code training used);
2. fingertips.onnx gives six labelled heatmaps at stride 4 with sub-cell offsets: every local peak of
   the strongest channel above ``threshold`` is a tip in that view (its channel names the finger).
   Two balls that overlap in a view make one peak (a cell is about a ball radius); the part of the
   ball mask that no peak explains seeds one more tip each (:meth:`LearnedDetector._missed_balls`),
   and a blob of the mask with fewer seeds than balls by its area is seeded as the colour detector
   seeds its merged blobs (:meth:`LearnedDetector._merged_balls`: balls overlapping by more than half
   a radius, which leave too little beside the peak);
3. boundary.onnx gives per pixel (at S/2 in the shipped model, read bilinearly) the finger (F1..F6),
   palm or background, and whether it is a fingertip ball. Its logits (finger against the rest, ball)
   are resized to the view's full resolution, where a logit's zero crossing falls between coarse cells
   as the edge does: the finger classes minus the balls are the body mask whose edges are the side
   boundaries; the ball mask refines each keypoint to sub-pixel precision with the same fixed-radius
   circle fit the colour detector uses (:func:`vision.detect.fit_disk`), which holds when part of the
   ball is hidden. First the frame's own colours around the keypoint are split into ball and
   surroundings at full resolution (:mod:`vision.learned.refine`, all tips of the frame in one batch);
   where that split is not clean, the model's ball mask is fitted. In a pinhole view each ball has its
   own radius (its depth's: 0.85–1.3 times the view's radius at the hand's origin on the simulated
   rig), read off the model's mask and the split (:func:`vision.learned.refine.refine_balls`); fitted
   with the view's one radius, the whole balls' first centres were 2.1 px off (median) rather than
   0.13. Each fitted ball is then cut out of the body as its disk (centre, its radius, and one pixel
   around it) rather than as the model's blob, whose edge wanders where the ball meets its finger,
   just where the finger's local axis is measured;
4. the thumbs' sides (where the model's coarse classes say F5 or F6) are snapped to the frame's own
   pixels within ``snap_px`` of the model's edges (:mod:`vision.learned.sides`): the model's S/2 sides
   put the thumbs' tip directions and slopes off by more than the colour detector's.

Each view's detections hold, for the ball refit of the transmitter (:mod:`vision.ball_refit`, which
fits every triangulated tip again with the outline its 3D position projects), the view's image and a
full-resolution ball mask: the model's, with each refined tip's colour split written in around it. The
refit then reads the balls' edges off the frame's pixels, as it does the colour detector's: the models
find and label the balls, the image places them. Given the model's mask alone (its edges a pixel or two
off) and no image, the refit had the tips 0.52 mm off in 3D (median) on pinhole frames, the colour
detector's 0.04 (`softhand eval-vision --camera pinhole --detector learned`).

Tips come out as :class:`LabelledTip` (a :class:`~vision.detect.TipDetection` that also names its finger);
the transmitter still labels them by geometry, the model's label is kept for inspection.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from kinematics.names import FINGERS
from vision.calib import Calibration
from vision.detect import (
    Detections,
    TipDetection,
    ViewDetections,
    ball_radius_range,
    disk_candidates,
    fit_disks,
)
from vision.learned.preprocess import frame_batch, grid_to_view, sigmoid
from vision.learned.refine import refine_balls
from vision.learned.refine import warm_up as warm_up_refine
from vision.learned.runtime import ModelError, OnnxModel
from vision.learned.sides import snap_sides
from vision.learned.sides import warm_up as warm_up_sides

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
TIPS_MODEL = MODELS_DIR / "fingertips.onnx"
BOUNDARY_MODEL = MODELS_DIR / "boundary.onnx"
N_CLASSES = 8  # background, F1..F6, palm
_AROUND = np.ones((3, 3), np.uint8)  # a pixel's (or a cell's) eight neighbours


@dataclass(frozen=True)
class LabelledTip(TipDetection):
    """A fingertip found by the keypoint model: ``finger`` its label, ``score`` the heatmap peak (0..1)."""

    finger: str = ""
    score: float = 0.0


@dataclass
class LearnedViewDetections(ViewDetections):
    """A view's detections plus, on request, the per-finger label image ``fingers`` (h, w) uint8: 0 none,
    1..6 the finger F1..F6 seen at each flipped-view pixel (the finger masks the segmentation IoU is
    scored on). It is made from ``class_logits`` (8, R, R), the boundary model's class logits of the
    view, when first read: scoring needs it, reconstruction does not, so it is not part of the
    detection's cost."""

    class_logits: np.ndarray | None = None
    _fingers: np.ndarray | None = field(default=None, repr=False)

    @property
    def fingers(self) -> np.ndarray | None:
        if self._fingers is None and self.class_logits is not None and self.body is not None:
            self._fingers = finger_labels(self.class_logits, (self.body.shape[1], self.body.shape[0]))
        return self._fingers

    def finger_mask(self, finger: str) -> np.ndarray:
        labels = self.fingers
        if labels is None:
            raise ModelError("finger masks were not computed: make the detector with finger_labels=True")
        return labels == 1 + FINGERS.index(finger)


def finger_labels(logits: np.ndarray, view_wh: tuple[int, int]) -> np.ndarray:
    """Per-pixel finger (h, w) uint8 (0 none, 1..6) from class logits (8, R, R), at view resolution: the
    class of the largest bilinearly interpolated logit."""
    w, h = view_wh
    up = cv2.resize(np.ascontiguousarray(logits.transpose(1, 2, 0)), (w, h), interpolation=cv2.INTER_LINEAR)
    cls = np.argmax(up, axis=2).astype(np.uint8)
    cls[cls > len(FINGERS)] = 0  # palm
    return cls


class LearnedDetector:
    """Fingertips and finger boundaries from the two shipped ONNX models (or others of the same layout).

    ``threshold`` is the heatmap peak (0..1) a tip needs; ``finger_labels`` keeps each view's class
    logits so its per-finger masks can be read (:class:`LearnedViewDetections`, for scoring; made only
    when read); ``refine`` refines each tip centre at full resolution (:mod:`vision.learned.refine`);
    ``snap_px`` (px, 0: off) how far from the model's edges the thumbs' sides may move when snapped to
    the frame's colours (:mod:`vision.learned.sides`).
    The boundary model may give its logits at the input's resolution S or coarser (S/2 in the shipped
    model): they are read bilinearly interpolated to the view's resolution either way.
    """

    name = "learned"

    def __init__(
        self,
        tips_model: str | Path = TIPS_MODEL,
        boundary_model: str | Path = BOUNDARY_MODEL,
        threshold: float = 0.2,
        finger_labels: bool = False,
        refine: bool = True,
        exact_balls: bool = True,
        missed_balls: bool = True,
        snap_px: int = 3,
    ) -> None:
        self.tips = OnnxModel(tips_model)
        self.boundary = OnnxModel(boundary_model)
        self.threshold = threshold
        self.finger_labels = finger_labels
        self.refine = refine
        self.exact_balls = exact_balls
        self.missed_balls = missed_balls
        self.snap_px = snap_px
        self.size, self.seg_size = self._check_models()
        self.grid = self.size // 4
        warm_up_refine()  # the compiled loops, now rather than on the first frame
        warm_up_sides()

    def _check_models(self) -> tuple[int, int]:
        for m in (self.tips, self.boundary):
            m.expect_io(1, 1, "a softhand model (input 'image', output 'output')")
            m.expect_shape(m.inputs[0], ("N", 3, "S", "S"), "a batch of RGB view crops")
        size = self.tips.inputs[0].shape[2]
        if not isinstance(size, int):
            meta = self.tips.metadata.get("softhand.input_size")
            if meta is None:
                raise self.tips.fail("input 'image' has no fixed size and no softhand.input_size metadata")
            size = int(meta)
        if size % 4:
            raise self.tips.fail(f"input size {size} must be a multiple of 4 (keypoints at stride 4)")
        s_b = self.boundary.inputs[0].shape[2]
        if isinstance(s_b, int) and s_b != size:
            raise self.boundary.fail(f"input size {s_b} differs from {self.tips.name}'s {size}")
        # exports leave output dims symbolic: check what the models make of one blank batch
        probe = np.zeros((1, 3, size, size), np.float32)
        g = size // 4
        self.tips.check_output(
            0, self.tips.run({self.tips.inputs[0].name: probe})[0], (1, 8, g, g), "6 heatmaps + 2 offsets"
        )
        seg = self.boundary.run({self.boundary.inputs[0].name: probe})[0]
        r = seg.shape[-1] if seg.ndim == 4 and seg.shape[-1] > 0 and size % seg.shape[-1] == 0 else size
        self.boundary.check_output(
            0, seg, (1, N_CLASSES + 1, r, r), f"8 class logits + 1 ball logit at S or S/k (S = {size})"
        )
        return size, r

    def detect(self, frame: np.ndarray, calib: Calibration) -> Detections:
        t0 = time.perf_counter()
        names, batch = frame_batch(frame, calib, self.size)
        t1 = time.perf_counter()
        heat_out = self.tips.run({self.tips.inputs[0].name: batch})[0]
        t2 = time.perf_counter()
        seg_out = self.boundary.run({self.boundary.inputs[0].name: batch})[0]
        t3 = time.perf_counter()
        # the finger-vs-rest logit, log Σ exp over F1..F6 − log Σ exp over background and palm, and the
        # ball logit are what is interpolated: across an edge a logit runs about linearly with the
        # distance, so its zero crossing between two coarse cells lands where the edge is; a
        # probability saturates within a cell, and its 0.5 crossing snaps to the middle between cells
        logits = seg_out[:, :N_CLASSES]
        e = np.exp(logits - logits.max(axis=1, keepdims=True))
        lo_finger = np.ascontiguousarray(
            np.log(e[:, 1:7].sum(axis=1)) - np.log(e[:, 0] + e[:, 7]), dtype=np.float32
        )
        lo_ball = np.ascontiguousarray(seg_out[:, N_CLASSES], dtype=np.float32)
        crops, balls, fingers, radii, ranges = [], [], [], [], []
        for k, name in enumerate(names):
            view = calib.views[name]
            # the logits to the view's resolution, bilinear (one plane at a time: OpenCV's
            # single-channel path is several times faster); the model's half-way contour is the edge
            # (the tubes' dark, shaded rims defeat a colour split there)
            balls.append(
                (cv2.resize(lo_ball[k], view.size, interpolation=cv2.INTER_LINEAR) > 0.0).view(np.uint8)
            )
            fingers.append(cv2.resize(lo_finger[k], view.size, interpolation=cv2.INTER_LINEAR) > 0.0)
            crops.append(view.crop(frame))
            radii.append(calib.marker_radius_mm / view.mm_per_px)
            ranges.append(ball_radius_range(view, calib) or (radii[-1], radii[-1]))
        coarse = lo_ball > 0.0 if self.missed_balls else None
        if self.snap_px:
            # the model's coarse cells: its palm (where the finger mask must not grow), and its thumbs
            # and the cells around them (where the finger mask's sides are snapped)
            palm = (logits[:, 7] > logits[:, 0]) & (lo_finger < 0)
            # a cell's class is the one whose exp(logit − max) is 1 (np.argmax over the classes costs
            # twenty times as much)
            f5, f6 = 1 + FINGERS.index("F5"), 1 + FINGERS.index("F6")
            thumbs = ((e[:, f5] == 1.0) | (e[:, f6] == 1.0)).view(np.uint8)
            near = [cv2.dilate(t, _AROUND).view(bool) for t in thumbs]
        # the full-resolution ball masks the ball refit reads (vision.ball_refit): the model's, with
        # each refined tip's colour split written in around it
        masks = [b > 0 for b in balls]
        sizes = [calib.views[n].size for n in names]
        pinhole = any(calib.views[n].model == "pinhole" for n in names)
        tips = self._tips(
            heat_out,
            balls,
            crops,
            np.array(radii),
            sizes,
            coarse,
            np.array(ranges) if pinhole else None,
            masks,
        )
        views: dict[str, ViewDetections] = {}
        for k, name in enumerate(names):
            marker = ball_disks(balls[k], tips[k]) if self.exact_balls else balls[k]
            ball = marker > 0
            finger = fingers[k]
            if self.snap_px:
                finger = snap_sides(finger, crops[k], palm[k], near[k], ball, self.snap_px)
            # the balls are not body, nor the pixel around them: the model counts a ball's blurred edge
            # as its finger, a ring that joins a thumb's silhouette round its ball, and the slope's
            # skeleton then loops round it (thumb slope error median 3.3° → 2.9°, `softhand
            # eval-vision --detector learned`)
            body = finger & ~cv2.dilate(marker, _AROUND).view(bool)
            cl = logits[k] if self.finger_labels else None
            views[name] = LearnedViewDetections(name, tips[k], body, masks[k], crops[k], class_logits=cl)
        t4 = time.perf_counter()
        timings = {
            "preprocess_ms": (t1 - t0) * 1e3,
            "tips_model_ms": (t2 - t1) * 1e3,
            "boundary_model_ms": (t3 - t2) * 1e3,
            "postprocess_ms": (t4 - t3) * 1e3,
        }
        return Detections(views, timings)

    @staticmethod
    def _missed_balls(
        coarse: np.ndarray,
        balls: list[np.ndarray],
        tips_uv: list[np.ndarray],
        sizes: list[tuple[int, int]],
        radii: np.ndarray,
    ) -> list[np.ndarray]:
        """Per view, seeds (M, 2) view pixels of the balls that no keypoint explains: two balls that
        overlap in a view make one heatmap peak (the keypoints are at stride 4, about a ball radius
        apart), but the ball mask shows both. ``coarse`` (V, R, R) bool the model's ball masks at its
        own resolution; per view ``balls`` (h, w) uint8 at the view's, ``tips_uv`` (T, 2) the keypoints,
        ``sizes`` (w, h) and ``radii`` the ball's radius (px).

        What is left of the coarse mask once a disk around every keypoint is cut out (a few thousand
        cells: no full-resolution pass), where it is a fifth of a disk or more, seeds a fixed-radius fit
        to the full-resolution mask's outline near it (all seeds of the frame in one fit).
        """
        r_y, r_x = coarse.shape[1:]
        found_view, seeds, pts = [], [], []
        for k, ball in enumerate(balls):
            radius = radii[k]
            sx, sy = sizes[k][0] / r_x, sizes[k][1] / r_y
            rest = coarse[k]
            if len(tips_uv[k]):
                # cell centres in view pixels, as the bilinear resize places them
                xs = (np.arange(r_x) + 0.5) * sx - 0.5
                ys = (np.arange(r_y) + 0.5) * sy - 0.5
                t = tips_uv[k]
                d2 = (xs[None, None, :] - t[:, :1, None]) ** 2 + (ys[None, :, None] - t[:, 1:, None]) ** 2
                rest = rest & (d2.min(axis=0) > (radius + 3.0) ** 2)  # keypoints: good to a pixel or two
            if not rest.any():
                continue
            _, _, stats, cents = cv2.connectedComponentsWithStats(rest.view(np.uint8), connectivity=8)
            big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] * sx * sy >= 0.2 * np.pi * radius * radius) + 1
            h, w = ball.shape
            reach = int(np.ceil(2.5 * radius))
            for x, y in (cents[big] + 0.5) * (sx, sy) - 0.5:  # the mask's outline near it, in a window
                x0, y0 = max(0, int(x) - reach), max(0, int(y) - reach)
                x1, y1 = min(w, int(x) + reach + 1), min(h, int(y) + reach + 1)
                cs, _ = cv2.findContours(
                    np.ascontiguousarray(ball[y0:y1, x0:x1]),
                    cv2.RETR_EXTERNAL,
                    cv2.CHAIN_APPROX_NONE,
                    offset=(x0, y0),
                )
                if cs:
                    found_view.append(k)
                    seeds.append((x, y))
                    pts.append(np.vstack([c.reshape(-1, 2) for c in cs]).astype(float))
        out = [np.zeros((0, 2)) for _ in balls]
        if not seeds:
            return out
        view_of = np.array(found_view)
        seed = np.array(seeds, float)
        c, sup = fit_disks(pts, radii[view_of] - 0.5, seed)
        good = (sup >= 0.25) & np.all(np.isfinite(c), axis=1) & (np.hypot(*(c - seed).T) < radii[view_of])
        for k in set(view_of[good].tolist()):
            out[k] = c[good & (view_of == k)]
        return out

    @staticmethod
    def _merged_balls(
        coarse: np.ndarray, ball: np.ndarray, radius: float, taken: list[np.ndarray]
    ) -> np.ndarray:
        """Seeds (M, 2) view pixels for the balls that overlap so much that neither the heatmap peaks
        nor what they leave of the ball mask tell them apart: ``coarse`` (R, R) bool the model's ball
        mask at its own resolution, ``ball`` (h, w) uint8 at the view's, ``radius`` the ball's (px),
        ``taken`` the seeds found already ((T, 2) arrays). A blob of the coarse mask larger than one ball
        that holds fewer of those seeds than it may have balls by its area is seeded at full
        resolution, in its box, as the colour detector seeds its merged blobs (:func:`vision.detect.disk_candidates`:
        circles of the known radius and distance-transform peaks).
        """
        h, w = ball.shape
        r_y, r_x = coarse.shape
        sx, sy = w / r_x, h / r_y
        full = np.pi * radius * radius
        n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(coarse.view(np.uint8), connectivity=8)
        big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] * sx * sy > 1.25 * full) + 1
        if len(big) == 0:
            return np.zeros((0, 2))
        have = np.concatenate([np.reshape(t, (-1, 2)) for t in taken])
        inside = np.zeros(n_lab, int)
        if len(have):
            cx = np.clip(((have[:, 0] + 0.5) / sx).astype(int), 0, r_x - 1)
            cy = np.clip(((have[:, 1] + 0.5) / sy).astype(int), 0, r_y - 1)
            inside = np.bincount(labels[cy, cx], minlength=n_lab)
        out = []
        for b in big.tolist():
            x, y, bw, bh = stats[b, :4].tolist()
            box = (
                max(0, int(x * sx) - 3),
                max(0, int(y * sy) - 3),
                min(w, int(np.ceil((x + bw) * sx)) + 3),
                min(h, int(np.ceil((y + bh) * sy)) + 3),
            )
            # the blob's area at full resolution (its coarse cells overstate a ball's by a third): two
            # balls 0.6 radii apart or more cover 1.38 balls or more, two that only touch 2; a blob
            # with less than 1.3 balls' area for each seed it holds has a seed for each ball
            area = np.count_nonzero(ball[box[1] : box[3], box[0] : box[2]]) / full
            if area <= 1.25 or area < 1.3 * inside[b]:
                continue
            for _, _, merged, ps in disk_candidates(ball, radius, box).blobs:
                for p in ps if merged else []:
                    if len(have) == 0 or np.hypot(*(have - p).T).min() >= 0.5 * radius:
                        out.append(p)
        return np.array(out, float).reshape(-1, 2)

    def _tips(
        self,
        heat_out: np.ndarray,
        balls: list[np.ndarray],
        crops: list[np.ndarray],
        radii: np.ndarray,
        sizes: list[tuple[int, int]],
        coarse_balls: np.ndarray | None = None,
        ranges: np.ndarray | None = None,
        masks: list[np.ndarray] | None = None,
    ) -> list[list[TipDetection]]:
        """Keypoints of every view: ``heat_out`` (V, 8, G, G) the tips model's output (heat logits and
        offsets), per view its ball mask (h, w) uint8 and crop (h, w, 3) (flipped-view pixels), ball
        radius (px) and size (w, h); ``ranges`` (V, 2) px each view's range of ball radii where they
        differ (pinhole views; None: one radius each), ``masks`` the views' full-resolution ball masks
        (h, w) bool that the refinement writes its colour splits into
        (:func:`~vision.learned.refine.refine_balls`).

        Tips are the local maxima (3×3) of the strongest finger channel above ``threshold``: the model
        finds balls far more reliably than it names them, and the transmitter names them by geometry.
        All peaks of the frame are refined at once (:func:`~vision.learned.refine.refine_balls`); where
        a refinement is not clean (a crowded or washed-out ball) the model's own ball mask is fitted.
        """
        strongest = heat_out[:, :6].max(axis=1)  # logits: the sigmoid keeps the order of the peaks
        cand_view, cand_cell, cand_uv = self._peaks(heat_out, strongest, len(balls), sizes)
        if coarse_balls is not None:
            peaks_uv = [np.zeros((0, 2)) if len(q) == 0 else q.reshape(-1, 2) for q in cand_uv]
            missed = self._missed_balls(coarse_balls, balls, peaks_uv, sizes, radii)
            for k, seeds in enumerate(missed):
                seeds = np.concatenate(
                    [seeds, self._merged_balls(coarse_balls[k], balls[k], radii[k], [peaks_uv[k], seeds])]
                )
                cand_view += [k] * len(seeds)
                cand_cell += [None] * len(seeds)
                cand_uv.append(seeds)
        n = len(cand_view)
        view_of = np.array(cand_view, int)
        uv = np.concatenate(cand_uv).reshape(n, 2)
        r = radii[view_of] if n else np.zeros(0)
        r_range = ranges[view_of] if ranges is not None and n else None
        final, support, ok, r = self._refined(crops, balls, view_of, uv, r, r_range, masks)
        _fit_ball_masks(balls, view_of, uv, r, final, support, ~ok)
        return self._one_tip_per_ball(
            len(balls), heat_out, strongest, view_of, cand_cell, uv, r, final, support, ok
        )

    def _peaks(
        self, heat_out: np.ndarray, strongest: np.ndarray, views: int, sizes: list[tuple[int, int]]
    ) -> tuple[list[int], list[tuple[int, int] | None], list[np.ndarray]]:
        """The model's peaks, strongest first in each view: per peak its view and (row, col) heat cell, and
        per view the peaks' (n, 2) keypoints (px, flipped view) with the model's sub-cell offsets."""
        g = heat_out.shape[-1]
        floor = np.log(self.threshold / (1.0 - self.threshold))
        cand_view: list[int] = []
        cand_cell: list[tuple[int, int] | None] = []
        cand_uv: list[np.ndarray] = []
        for k in range(views):
            s = strongest[k]
            peaks = (s >= cv2.dilate(s, np.ones((3, 3), np.uint8))) & (s >= floor)
            ys, xs = np.nonzero(peaks)
            order = np.argsort(-s[ys, xs], kind="stable")
            ys, xs = ys[order], xs[order]
            q = np.stack([xs + heat_out[k, 6, ys, xs], ys + heat_out[k, 7, ys, xs]], axis=-1)
            cand_view += [k] * len(ys)
            cand_cell += list(zip(ys.tolist(), xs.tolist(), strict=True))
            cand_uv.append(grid_to_view(q, sizes[k], (g, g)))
        return cand_view, cand_cell, cand_uv

    def _refined(
        self,
        crops: list[np.ndarray],
        balls: list[np.ndarray],
        view_of: np.ndarray,
        uv: np.ndarray,
        r: np.ndarray,
        r_range: np.ndarray | None = None,
        masks: list[np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The (n, 2) keypoints ``uv`` (px) refined on the pixels: the refined centres where the fit is clean
        (the keypoints elsewhere), their (n,) support, (n,) which are clean, and (n,) the ball radii (px)
        they were fitted with (``r`` elsewhere). ``r_range`` and ``masks`` as
        :func:`~vision.learned.refine.refine_balls` takes them."""
        n = len(view_of)
        final = uv.copy()
        support = np.zeros(n)
        if not (self.refine and n):
            return final, support, np.zeros(n, bool), r
        got = refine_balls(crops, balls, view_of, uv, r, radius_range=r_range, masks=masks)
        fine, sup, ok = got.centres, got.support, got.ok
        # within a radius: a ball half hidden has its keypoint up to ~0.6 radii off its centre
        # (refine_balls re-seeds the fit around it); a neighbouring ball lies farther
        ok &= (sup >= 0.3) & (np.hypot(*(fine - uv).T) < got.radius)
        final[ok], support[ok] = fine[ok], sup[ok]
        return final, support, ok, np.where(ok, got.radius, r)

    @staticmethod
    def _one_tip_per_ball(
        views: int,
        heat_out: np.ndarray,
        strongest: np.ndarray,
        view_of: np.ndarray,
        cand_cell: list[tuple[int, int] | None],
        uv: np.ndarray,
        r: np.ndarray,
        final: np.ndarray,
        support: np.ndarray,
        ok: np.ndarray,
    ) -> list[list[TipDetection]]:
        """Per view the tips, candidates in order (the model's peaks strongest first, then the balls it
        missed), a candidate left out where it lies on a ball already taken. A peak is named by its
        strongest finger channel, with that channel's probability as score."""
        out: list[list[TipDetection]] = [[] for _ in range(views)]
        taken: list[list[tuple[float, float]]] = [[] for _ in range(views)]  # out's centres, as floats
        # the distances in Python floats: a few hundred pairs per frame, where numpy's per-call cost
        # was most of this function's time
        uv_f, final_f, r_f = uv.tolist(), final.tolist(), r.tolist()
        for j in range(len(view_of)):
            k = view_of[j]
            cell = cand_cell[j]
            (ux, uy), (fx, fy), rj = uv_f[j], final_f[j], r_f[j]
            if cell is None:
                # a ball the peaks missed: only where refined cleanly (the model's mask alone puts a
                # partly hidden ball a pixel or two off) and not a ball already taken
                if ok[j] and all(math.hypot(fx - tx, fy - ty) >= 0.5 * rj for tx, ty in taken[k]):
                    out[k].append(
                        LabelledTip(final[j], float(support[j]), float(np.pi * r[j] * r[j]), "", 0.0)
                    )
                    taken[k].append((fx, fy))
                continue
            # one ball, one tip: a weaker peak on a ball already taken is the same ball
            if any(
                math.hypot(ux - tx, uy - ty) < 0.8 * rj or math.hypot(fx - tx, fy - ty) < 0.5 * rj
                for tx, ty in taken[k]
            ):
                continue
            cy, cx = cell
            score = float(sigmoid(strongest[k, cy, cx]))
            finger = FINGERS[int(np.argmax(heat_out[k, :6, cy, cx]))]
            out[k].append(LabelledTip(final[j], float(support[j]), float(np.pi * r[j] * r[j]), finger, score))
            taken[k].append((fx, fy))
        return out


def ball_disks(ball: np.ndarray, tips: list[TipDetection]) -> np.ndarray:
    """The view's ball mask (h, w) uint8 with each fitted tip's ball drawn as its disk (centre and
    the radius it was fitted with, from its ``area_px``) instead of the model's blob around it: the
    model's ball edge wanders by a pixel or two where the ball meets its finger, which is where the
    finger's local axis starts."""
    fitted = [t for t in tips if t.support > 0]
    if not fitted:
        return ball
    out = ball.copy()
    one = 1 << 4  # cv2 drawing with 1/16 px centres and radii
    disks = [
        ((round(t.uv[0] * one), round(t.uv[1] * one)), math.sqrt(t.area_px / math.pi) * one) for t in fitted
    ]
    for c, r in disks:
        cv2.circle(out, c, round(1.6 * r), 0, -1, cv2.LINE_8, 4)
    for c, r in disks:
        cv2.circle(out, c, round(r), 1, -1, cv2.LINE_8, 4)
    return out


def _fit_ball_masks(
    balls: list[np.ndarray],
    view_of: np.ndarray,
    uv: np.ndarray,
    r: np.ndarray,
    final: np.ndarray,
    support: np.ndarray,
    todo: np.ndarray,
) -> None:
    """For the candidates ``todo`` (n,) bool, fit a disk of radius ``r`` - 0.5 px to the model's ball mask
    outline around each keypoint ``uv`` (n, 2) px; where the fit is good, write its centre into ``final``
    (n, 2) and its support into ``support`` (n,) in place."""
    rest = np.flatnonzero(todo)
    if not len(rest):
        return
    outline: dict[int, np.ndarray] = {}
    for k in set(view_of[rest].tolist()):
        cs, _ = cv2.findContours(balls[k], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outline[k] = np.vstack([c.reshape(-1, 2) for c in cs]) if cs else np.zeros((0, 2), int)
    c, sup = fit_disks([outline[k] for k in view_of[rest]], r[rest] - 0.5, uv[rest])
    good = (sup >= 0.25) & np.all(np.isfinite(c), axis=1) & (np.hypot(*(c - uv[rest]).T) < 0.6 * r[rest])
    final[rest[good]], support[rest[good]] = c[good], sup[good]
