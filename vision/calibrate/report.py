"""What the calibration tells about itself, per view: its reprojection error, how many frames and corners
it saw, and how much of the view the board covered (with a warning where that is too little to trust the
lens model there)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from vision.calibrate.bundle import BundleResult
from vision.calibrate.observe import BoardObservation
from vision.view_region import ViewRegion

#: Below this share of its area covered by the board, a view's distortion is extrapolated: warned.
MIN_COVERAGE = 0.3
#: Fewer frames of the board than this in a view: warned.
MIN_FRAMES = 5
#: A view's reprojection RMS above this (px) points at a bad detection or a wrong region: warned.
MAX_RMS_PX = 0.5


@dataclass(frozen=True)
class ViewReport:
    """One view's figures: ``rms_px`` and ``max_px`` reprojection error, ``frames`` and ``corners`` used,
    ``coverage`` 0..1 (share of the view's area inside the convex hull of some frame's corners)."""

    view: str
    rms_px: float
    max_px: float
    frames: int
    corners: int
    coverage: float

    def warnings(self) -> list[str]:
        out = []
        if self.coverage < MIN_COVERAGE:
            out.append(
                f"view {self.view}: the board covered {100 * self.coverage:.0f} % of the view (< "
                f"{100 * MIN_COVERAGE:.0f} %): film it nearer the view's edges and corners"
            )
        if self.frames < MIN_FRAMES:
            out.append(f"view {self.view}: the board was found in {self.frames} frames (< {MIN_FRAMES})")
        if self.rms_px > MAX_RMS_PX:
            out.append(
                f"view {self.view}: reprojection RMS {self.rms_px:.2f} px (> {MAX_RMS_PX} px): check its "
                "region and flip, and the frames' focus"
            )
        return out

    def as_dict(self) -> dict:
        return asdict(self)


def coverage(view: ViewRegion, observations: list[BoardObservation]) -> float:
    """The share (0..1) of the view's pixels inside the union of each frame's corners' convex hull."""
    w, h = view.size
    mask = np.zeros((h, w), np.uint8)
    for o in observations:
        hull = cv2.convexHull(np.round(o.uv).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillConvexPoly(mask, hull, 1)
    return float(mask.mean())


def view_reports(
    result: BundleResult, views: dict[str, ViewRegion], observations: list[BoardObservation]
) -> list[ViewReport]:
    """Every calibrated view's figures, in the views' order."""
    p = result.problem
    out = []
    for i, name in enumerate(p.view_names):
        err = result.errors[p.view == i]
        mine = [o for o in observations if o.view == name]
        out.append(
            ViewReport(
                name,
                float(np.sqrt(np.mean(err**2))),
                float(err.max()),
                len({int(f) for f in p.frame[p.view == i]}),
                len(err),
                coverage(views[name], mine),
            )
        )
    return out


__all__ = ["MAX_RMS_PX", "MIN_COVERAGE", "MIN_FRAMES", "ViewReport", "coverage", "view_reports"]
