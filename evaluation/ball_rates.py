"""The fingertip-ball detection rate by how much of the ball a view shows (``softhand eval-vision``).

A ball in a view is *detected* when the detector reports a tip within :data:`MATCH_MM` (at the ball, in the
view's pixels: ``MATCH_MM / mm_per_px_at``) of its true projected centre. Each ball of each view of each
frame is counted in the bin of its visible share (the renderer's ``tips_share``: the seen part of the
ball's own silhouette): ≥ 90 %, 50–90 %, 30–50 %; a ball showing less than 30 % is not counted. The
targets (issue 16): ≥ 99 %, ≥ 98 %, ≥ 90 %.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.render import RenderResult
from vision.calib import Calibration
from vision.detect import Detections

#: How near (mm at the ball) a detection must be to the true centre to count as the ball's.
MATCH_MM = 1.0
#: The bins: (label, lowest share, highest share (exclusive but the first), target rate).
BINS = (("≥ 90 %", 0.9, 1.01, 0.99), ("50–90 %", 0.5, 0.9, 0.98), ("30–50 %", 0.3, 0.5, 0.90))


class BallRates:
    """Counts, per visible-share bin, the balls seen and the balls detected, over frames and views."""

    def __init__(self, calib: Calibration) -> None:
        self.calib = calib
        self.seen = np.zeros(len(BINS), int)
        self.found = np.zeros(len(BINS), int)

    def add(self, truth: RenderResult, det: Detections | None) -> None:
        """One frame: its truth (``tips_share``, ``tips_px``) and what the detector found (None: nothing)."""
        for name, view in self.calib.views.items():
            share = truth.tips_share.get(name)
            if share is None:
                continue
            uv = view.from_composite(truth.tips_px[name])  # (6, 2) flipped-view pixels
            tol = MATCH_MM / view.mm_per_px_at(truth.pose.tips)  # (6,) px
            vd = det.views.get(name) if det is not None else None
            found = np.array([t.uv for t in vd.tips]).reshape(-1, 2) if vd is not None else np.zeros((0, 2))
            for i, s in enumerate(share.tolist()):
                b = next((k for k, (_, lo, hi, _) in enumerate(BINS) if lo <= s < hi), None)
                if b is None:
                    continue
                self.seen[b] += 1
                if len(found) and np.min(np.hypot(*(found - uv[i]).T)) <= tol[i]:
                    self.found[b] += 1

    def report(self) -> dict[str, Any]:
        """Per bin: ``balls`` counted, ``detected``, ``rate`` (None without balls) and ``target``."""
        return {
            label: {
                "balls": int(self.seen[k]),
                "detected": int(self.found[k]),
                "rate": float(self.found[k] / self.seen[k]) if self.seen[k] else None,
                "target": target,
            }
            for k, (label, _, _, target) in enumerate(BINS)
        }


def ball_rate_lines(rates: dict[str, Any]) -> list[str]:
    """The lines ``eval-vision`` prints for a :meth:`BallRates.report`."""
    parts = []
    for label, r in rates.items():
        rate = "n/a" if r["rate"] is None else f"{100 * r['rate']:.1f} %"
        parts.append(f"{label} visible {rate} of {r['balls']} (target {100 * r['target']:.0f} %)")
    return [f"  balls detected       {'; '.join(parts)}"]


__all__ = ["BINS", "MATCH_MM", "BallRates", "ball_rate_lines"]
