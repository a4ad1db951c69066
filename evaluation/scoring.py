"""Segmentation IoU of the learned finger masks against the rendered truth, per finger, pooled over views."""

from __future__ import annotations

import numpy as np

from evaluation.truth import seen_labels
from kinematics.names import FINGERS
from sim.render import LABEL_FINGER, LABEL_MARKER, Renderer, RenderResult
from vision.detect import Detections


class MaskScorer:
    """Accumulates intersection and union of each finger's mask (body and ball) over frames and views.

    Truth is what a camera sees (:func:`evaluation.truth.seen_labels`: through the bottle's wall, not
    through its label), at the view's full resolution; the prediction is the detector's per-finger label
    image (``LearnedViewDetections.fingers``). A finger absent from both in a view adds nothing.
    """

    def __init__(self, renderer: Renderer) -> None:
        self.renderer = renderer
        self.inter = np.zeros(len(FINGERS))
        self.union = np.zeros(len(FINGERS))

    def add(self, truth: RenderResult, det: Detections | None) -> None:
        """Score one frame; ``truth`` rendered with ``labels=True``."""
        if det is None:
            return
        labels, _ = seen_labels(self.renderer, truth)
        for name, vd in det.views.items():
            pred = getattr(vd, "fingers", None)
            if pred is None or name not in labels:
                continue
            lab = labels[name]
            for i in range(len(FINGERS)):
                t = (lab == LABEL_FINGER + i) | (lab == LABEL_MARKER + i)
                p = pred == 1 + i
                self.inter[i] += np.count_nonzero(t & p)
                self.union[i] += np.count_nonzero(t | p)

    def report(self) -> dict[str, float | None]:
        """IoU (0..1) per finger F1..F6, and ``mean``; None where no pixels were scored."""
        out: dict[str, float | None] = {
            f: (float(self.inter[i] / self.union[i]) if self.union[i] else None)
            for i, f in enumerate(FINGERS)
        }
        vals = [v for v in out.values() if v is not None]
        out["mean"] = float(np.mean(vals)) if vals else None
        return out
