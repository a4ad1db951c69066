"""The learned detector: fingertip keypoints (fingertips.onnx) and finger segmentation (boundary.onnx).

It satisfies :class:`vision.detect.Detector`, so the :class:`~vision.reconstruct.Reconstructor` runs it
exactly as it runs the colour detector. Per frame, all views go through each model as one batch:

1. every view is cut from the frame with its mirror undone and area-resized to the models' input
   (:mod:`vision.learned.preprocess`, the same code training used);
2. fingertips.onnx gives six labelled heatmaps at stride 4 with sub-cell offsets: every local peak of
   the strongest channel above ``threshold`` is a tip in that view (its channel names the finger);
3. boundary.onnx gives per pixel the finger (F1..F6), palm or background, and whether it is a fingertip
   ball. Its probabilities are resized to the view's full resolution: the finger classes (minus the
   balls) are the body mask whose edges are the side boundaries; the ball mask refines each keypoint to
   sub-pixel precision with the same fixed-radius circle fit the colour detector uses
   (:func:`vision.detect.fit_disk`), which holds when part of the ball is hidden. First the frame's own
   colours around the keypoint are split into ball and surroundings at full resolution
   (:mod:`vision.learned.refine`); where that split is not clean, the model's ball mask is fitted.

Tips come out as :class:`LabelledTip` (a :class:`~vision.detect.TipDetection` that also names its finger);
the transmitter still labels them by geometry, the model's label is kept for inspection.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from kinematics.names import FINGERS
from vision.calib import Calibration
from vision.detect import Detections, TipDetection, ViewDetections, fit_disk
from vision.learned.preprocess import frame_batch, grid_to_view, sigmoid
from vision.learned.refine import refine_tip
from vision.learned.runtime import ModelError, OnnxModel

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
TIPS_MODEL = MODELS_DIR / "fingertips.onnx"
BOUNDARY_MODEL = MODELS_DIR / "boundary.onnx"
N_CLASSES = 8  # background, F1..F6, palm


@dataclass(frozen=True)
class LabelledTip(TipDetection):
    """A fingertip found by the keypoint model: ``finger`` its label, ``score`` the heatmap peak (0..1)."""

    finger: str = ""
    score: float = 0.0


@dataclass
class LearnedViewDetections(ViewDetections):
    """A view's detections plus, on request, ``fingers`` (h, w) uint8: 0 none, 1..6 the finger F1..F6
    seen at each flipped-view pixel (the finger masks the segmentation IoU is scored on)."""

    fingers: np.ndarray | None = None

    def finger_mask(self, finger: str) -> np.ndarray:
        if self.fingers is None:
            raise ModelError("finger masks were not computed: make the detector with finger_labels=True")
        return self.fingers == 1 + FINGERS.index(finger)


class LearnedDetector:
    """Fingertips and finger boundaries from the two shipped ONNX models (or others of the same layout).

    ``threshold`` is the heatmap peak (0..1) a tip needs; ``finger_labels`` also returns the per-finger
    masks at full resolution (for scoring; costs a few ms per frame); ``refine`` refines each tip centre
    at full resolution (:mod:`vision.learned.refine`).
    """

    name = "learned"

    def __init__(
        self,
        tips_model: str | Path = TIPS_MODEL,
        boundary_model: str | Path = BOUNDARY_MODEL,
        threshold: float = 0.2,
        finger_labels: bool = False,
        refine: bool = True,
    ) -> None:
        self.tips = OnnxModel(tips_model)
        self.boundary = OnnxModel(boundary_model)
        self.threshold = threshold
        self.finger_labels = finger_labels
        self.refine = refine
        self.size = self._check_models()
        self.grid = self.size // 4

    def _check_models(self) -> int:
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
        self.boundary.check_output(
            0,
            self.boundary.run({self.boundary.inputs[0].name: probe})[0],
            (1, N_CLASSES + 1, size, size),
            "8 class logits + 1 ball logit",
        )
        return size

    def detect(self, frame: np.ndarray, calib: Calibration) -> Detections:
        t0 = time.perf_counter()
        names, batch = frame_batch(frame, calib, self.size)
        t1 = time.perf_counter()
        heat_out = self.tips.run({self.tips.inputs[0].name: batch})[0]
        t2 = time.perf_counter()
        seg_out = self.boundary.run({self.boundary.inputs[0].name: batch})[0]
        t3 = time.perf_counter()
        heat = sigmoid(heat_out[:, :6])
        # P(finger) = Σ softmax over F1..F6; computed as 1 − P(background) − P(palm) without the full softmax
        logits = seg_out[:, :N_CLASSES]
        m = logits.max(axis=1, keepdims=True)
        e = np.exp(logits - m)
        p_finger = e[:, 1:7].sum(axis=1) / e.sum(axis=1)
        p_ball = sigmoid(seg_out[:, N_CLASSES])
        views: dict[str, ViewDetections] = {}
        for k, name in enumerate(names):
            view = calib.views[name]
            w, h = view.size
            ball = (cv2.resize(p_ball[k], (w, h), interpolation=cv2.INTER_LINEAR) > 0.5).astype(np.uint8)
            # the tubes' dark, shaded rims defeat a colour split: the model's half-way contour is the edge
            body = cv2.resize(p_finger[k], (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
            body &= ball == 0
            radius = calib.marker_radius_mm / view.mm_per_px
            tips = self._tips(heat[k], heat_out[k, 6:8], ball, view.crop(frame), radius)
            fingers = self._finger_labels(logits[k], (w, h)) if self.finger_labels else None
            views[name] = LearnedViewDetections(name, tips, body, ball > 0, fingers)
        t4 = time.perf_counter()
        timings = {
            "preprocess_ms": (t1 - t0) * 1e3,
            "tips_model_ms": (t2 - t1) * 1e3,
            "boundary_model_ms": (t3 - t2) * 1e3,
            "postprocess_ms": (t4 - t3) * 1e3,
        }
        return Detections(views, timings)

    def _tips(
        self,
        heat: np.ndarray,
        offset: np.ndarray,
        ball: np.ndarray,
        crop: np.ndarray,
        radius: float,
    ) -> list[TipDetection]:
        """Keypoints of one view: heat (6, G, G) probabilities, offset (2, G, G) cells, ball (h, w) uint8,
        crop (h, w, 3) the view itself (flipped-view pixels).

        Tips are the local maxima (3×3) of the strongest finger channel above ``threshold``: the model
        finds balls far more reliably than it names them, and the transmitter names them by geometry.
        """
        g = heat.shape[-1]
        view_wh = (ball.shape[1], ball.shape[0])
        strongest = heat.max(axis=0)
        peaks = (strongest >= cv2.dilate(strongest, np.ones((3, 3), np.uint8))) & (
            strongest >= self.threshold
        )
        ys, xs = np.nonzero(peaks)
        order = np.argsort(-strongest[ys, xs])
        contours = None
        out: list[TipDetection] = []
        for j in order:
            cy, cx = int(ys[j]), int(xs[j])
            score = float(strongest[cy, cx])
            q = np.array([cx + offset[0, cy, cx], cy + offset[1, cy, cx]])
            uv = grid_to_view(q, view_wh, (g, g))
            # one ball, one tip: a weaker peak on a ball already taken is the same ball
            if any(np.hypot(*(uv - t.uv)) < 0.8 * radius for t in out):
                continue
            support = 0.0
            fine = refine_tip(crop, ball, uv, radius) if self.refine else None
            if fine is not None and fine[1] >= 0.3 and np.hypot(*(fine[0] - uv)) < 0.5 * radius:
                uv, support = fine
            else:  # no clean colour split around it (a crowded or washed-out ball): fit the model's mask
                if contours is None:
                    cs, _ = cv2.findContours(ball, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
                    contours = (
                        np.vstack([c.reshape(-1, 2) for c in cs]).astype(float) if cs else np.zeros((0, 2))
                    )
                if len(contours):
                    c, sup = fit_disk(contours, radius - 0.5, uv)
                    if sup >= 0.25 and np.all(np.isfinite(c)) and np.hypot(*(c - uv)) < 0.6 * radius:
                        uv, support = c, sup
            finger = FINGERS[int(np.argmax(heat[:, cy, cx]))]
            out.append(LabelledTip(uv, support, float(np.pi * radius * radius), finger, score))
        return out

    def _finger_labels(self, logits: np.ndarray, view_wh: tuple[int, int]) -> np.ndarray:
        """Per-pixel finger (h, w) uint8 (0 none, 1..6) from class logits (8, S, S), at view resolution."""
        w, h = view_wh
        up = np.stack([cv2.resize(c, (w, h), interpolation=cv2.INTER_LINEAR) for c in logits])
        cls = np.argmax(up, axis=0).astype(np.uint8)
        cls[cls > len(FINGERS)] = 0  # palm
        return cls
