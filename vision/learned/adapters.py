"""Adapters for fingertip models that users bring from elsewhere: box detectors exported to ONNX.

Two output layouts are understood, each checked when the model is loaded (a model that does not fit
gets a :class:`~vision.learned.runtime.ModelError` naming the tensor and its shape):

* ``fasterrcnn`` — torchvision's Faster R-CNN export: input ``(3, H, W)`` float RGB 0..1 (one image,
  no batch axis), outputs ``boxes`` (N, 4) x1, y1, x2, y2 in input pixels, ``labels`` (N,) int64 and
  ``scores`` (N,) float, already thresholded and suppressed by the model.
* ``yolo`` — YOLO-style exports: input ``(1, 3, H, W)`` float RGB 0..1, letterboxed (aspect kept, padded
  with grey 114); one output either ``(1, 4 + C, A)`` (YOLOv8 and later: cx, cy, w, h, C class scores)
  or ``(1, A, 5 + C)`` (YOLOv5: cx, cy, w, h, objectness, C class scores), in input pixels; boxes are
  thresholded and suppressed here (``cv2.dnn.NMSBoxes``).

:class:`BoxTipDetector` runs such a model on every view of a frame and takes the centre of each box of
the fingertip class as a tip. Box models give no finger boundaries, so body masks come from another
detector given as ``bodies`` (the colour or the learned detector), or are left out (tip directions and
thumb slopes are then not measured).
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from vision.calib import Calibration
from vision.detect import Detections, Detector, TipDetection, ViewDetections
from vision.learned.runtime import ModelError, OnnxModel

LAYOUTS = ("fasterrcnn", "yolo")


class BoxLayout:
    """Pre- and post-processing of one box-model layout (see the module docstring)."""

    def __init__(self, model: OnnxModel) -> None:
        self.model = model

    def run(self, crop: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes (N, 4) x1 y1 x2 y2 in crop pixels, labels (N,) int, scores (N,) of a crop (h, w, 3) BGR."""
        raise NotImplementedError


class FasterRCNNLayout(BoxLayout):
    """torchvision ``fasterrcnn_*`` exports: ``(3, H, W)`` in; ``boxes``, ``labels``, ``scores`` out."""

    def __init__(self, model: OnnxModel) -> None:
        super().__init__(model)
        model.expect_io(1, 3, "torchvision Faster R-CNN (image → boxes, labels, scores)")
        model.expect_shape(model.inputs[0], (3, "H", "W"), "one RGB image, no batch axis")
        names = [o.name for o in model.outputs]
        self.order = [
            names.index(n) if n in names else k for k, n in enumerate(("boxes", "labels", "scores"))
        ]
        b, lab, s = (model.outputs[i] for i in self.order)
        model.expect_shape(b, ("N", 4), "boxes x1, y1, x2, y2")
        model.expect_shape(lab, ("N",), "class labels")
        model.expect_shape(s, ("N",), "scores")
        h, w = model.inputs[0].shape[1:3]
        self.fixed = (w, h) if isinstance(w, int) and isinstance(h, int) else None

    def run(self, crop: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h, w = crop.shape[:2]
        img = crop if self.fixed is None else cv2.resize(crop, self.fixed, interpolation=cv2.INTER_AREA)
        x = np.ascontiguousarray(img[:, :, ::-1].transpose(2, 0, 1), dtype=np.float32) / 255.0
        outs = self.model.run({self.model.inputs[0].name: x})
        boxes, labels, scores = (outs[i] for i in self.order)
        self.model.check_output(self.order[0], boxes, ("N", 4), "boxes x1, y1, x2, y2")
        n = len(boxes)
        self.model.check_output(self.order[1], labels, (n,), "one label per box")
        self.model.check_output(self.order[2], scores, (n,), "one score per box")
        boxes = boxes.astype(float)
        if self.fixed is not None:
            boxes = boxes * np.array([w / self.fixed[0], h / self.fixed[1]] * 2)
        return boxes, labels.astype(int), scores.astype(float)


class YoloLayout(BoxLayout):
    """YOLO-style exports: ``(1, 3, H, W)`` letterboxed in; ``(1, 4 + C, A)`` or ``(1, A, 5 + C)`` out."""

    def __init__(self, model: OnnxModel, score_threshold: float, iou_threshold: float = 0.5) -> None:
        super().__init__(model)
        model.expect_io(1, 1, "YOLO (images → one prediction tensor)")
        model.expect_shape(model.inputs[0], (1, 3, "H", "W"), "one letterboxed RGB image")
        h, w = model.inputs[0].shape[2:4]
        if not (isinstance(w, int) and isinstance(h, int)):
            raise model.fail(f"input {model.inputs[0].describe()} needs a fixed H and W (export with imgsz)")
        self.size = (w, h)
        model.expect_shape(model.outputs[0], (1, "C", "A"), "predictions, (1, 4 + C, A) or (1, A, 5 + C)")
        self.score_threshold = score_threshold
        self.iou_threshold = iou_threshold

    def run(self, crop: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h, w = crop.shape[:2]
        tw, th = self.size
        scale = min(tw / w, th / h)
        nw, nh = round(w * scale), round(h * scale)
        px, py = (tw - nw) // 2, (th - nh) // 2
        canvas = np.full((th, tw, 3), 114, np.uint8)
        canvas[py : py + nh, px : px + nw] = cv2.resize(crop, (nw, nh), interpolation=cv2.INTER_AREA)
        x = np.ascontiguousarray(canvas[:, :, ::-1].transpose(2, 0, 1)[None], dtype=np.float32) / 255.0
        (pred,) = self.model.run({self.model.inputs[0].name: x})
        self.model.check_output(0, pred, (1, None, None), "(1, 4 + C, A) or (1, A, 5 + C)")
        p = pred[0]
        if p.shape[0] < p.shape[1]:  # (4 + C, A): YOLOv8 and later, no objectness
            p = p.T
            if p.shape[1] < 5:
                raise self.model.fail(
                    f"output of shape {list(pred.shape)} has no class scores (need 4 + C rows)"
                )
            cls_scores = p[:, 4:]
        else:  # (A, 5 + C): YOLOv5, objectness times class score
            if p.shape[1] < 6:
                raise self.model.fail(
                    f"output of shape {list(pred.shape)} has no class scores (need 5 + C columns)"
                )
            cls_scores = p[:, 5:] * p[:, 4:5]
        labels = np.argmax(cls_scores, axis=1)
        scores = cls_scores[np.arange(len(p)), labels]
        keep = scores >= self.score_threshold
        cxcywh, labels, scores = p[keep, :4].astype(float), labels[keep], scores[keep].astype(float)
        boxes = np.column_stack(
            [
                cxcywh[:, 0] - cxcywh[:, 2] / 2,
                cxcywh[:, 1] - cxcywh[:, 3] / 2,
                cxcywh[:, 0] + cxcywh[:, 2] / 2,
                cxcywh[:, 1] + cxcywh[:, 3] / 2,
            ]
        )
        if len(boxes):
            xywh = [[b[0], b[1], b[2] - b[0], b[3] - b[1]] for b in boxes]
            idx = np.array(cv2.dnn.NMSBoxes(xywh, scores.tolist(), self.score_threshold, self.iou_threshold))
            idx = idx.reshape(-1).astype(int)
            boxes, labels, scores = boxes[idx], labels[idx], scores[idx]
        # undo the letterbox: input pixels → crop pixels
        boxes = (boxes - np.array([px, py, px, py])) / scale
        return boxes, labels.astype(int), scores


class BoxTipDetector:
    """Fingertips from a box-detector ONNX model (``layout`` ``fasterrcnn`` or ``yolo``) on every view.

    ``tip_label`` is the model's class index of a fingertip; ``score_threshold`` the score a box needs;
    ``bodies`` an optional detector whose body masks are passed through (for tip directions and slopes).
    """

    name = "boxes"

    def __init__(
        self,
        model: str | Path,
        layout: str,
        tip_label: int = 1,
        score_threshold: float = 0.5,
        bodies: Detector | None = None,
    ) -> None:
        self.model = OnnxModel(model)
        if layout == "fasterrcnn":
            self.layout: BoxLayout = FasterRCNNLayout(self.model)
        elif layout == "yolo":
            self.layout = YoloLayout(self.model, score_threshold)
        else:
            raise ModelError(f"{model}: unknown box layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
        self.tip_label = tip_label
        self.score_threshold = score_threshold
        self.bodies = bodies

    def detect(self, frame: np.ndarray, calib: Calibration) -> Detections:
        t0 = time.perf_counter()
        body_det = self.bodies.detect(frame, calib) if self.bodies is not None else None
        t1 = time.perf_counter()
        views: dict[str, ViewDetections] = {}
        for name, view in calib.views.items():
            boxes, labels, scores = self.layout.run(np.ascontiguousarray(view.crop(frame)))
            keep = (labels == self.tip_label) & (scores >= self.score_threshold)
            tips = [
                TipDetection(
                    np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]),
                    float(s),
                    float((b[2] - b[0]) * (b[3] - b[1])),
                )
                for b, s in zip(boxes[keep], scores[keep], strict=True)
            ]
            bd = body_det.views.get(name) if body_det is not None else None
            views[name] = ViewDetections(name, tips, bd.body if bd is not None else None)
        t2 = time.perf_counter()
        return Detections(views, {"bodies_ms": (t1 - t0) * 1e3, "boxes_ms": (t2 - t1) * 1e3})
