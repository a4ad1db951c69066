"""Full-resolution refinement of a learned fingertip: a local two-colour split, then the fixed-radius fit.

The models see each view at about a third of its resolution, so a ball's centre from their masks is good
to a few tenths of a pixel of the full view, not the hundredths the colour detector reaches on a clean
frame. Around each tip the models found, the ball's own colour and its surroundings' colour are read
from the frame itself (inside and just outside the model's ball mask; the outside as its two main
colours, water and the finger's body), every pixel of a small window is placed on the line between the
ball's colour and the surrounding colour that explains it best, and the half-way contour is fitted with the fixed-radius circle fit
of :func:`vision.detect.fit_disk`. Because both colours come from the frame, a colour cast, turbidity or
a lighting drift moves them together and the split still holds, where fixed HSV thresholds fail.
"""

from __future__ import annotations

import cv2
import numpy as np

from vision.detect import fit_disk


def refine_tip(
    crop: np.ndarray,
    ball: np.ndarray,
    uv: np.ndarray,
    radius: float,
    min_contrast: float = 12.0,
) -> tuple[np.ndarray, float] | None:
    """A sub-pixel ball centre (2,) near ``uv`` and its contour support (0..1), or None.

    ``crop`` (h, w, 3) uint8 the view (flipped-view pixels), ``ball`` (h, w) uint8 the model's ball mask
    at the same resolution, ``radius`` the ball's radius in pixels. None when the window has too little
    colour contrast between ball and surroundings (``min_contrast`` grey levels) or no contour to fit.
    """
    h, w = ball.shape
    reach = int(np.ceil(1.6 * radius)) + 2
    x0, x1 = max(0, int(uv[0]) - reach), min(w, int(uv[0]) + reach + 1)
    y0, y1 = max(0, int(uv[1]) - reach), min(h, int(uv[1]) + reach + 1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    win = crop[y0:y1, x0:x1].astype(np.float32)
    m = ball[y0:y1, x0:x1] > 0
    yy, xx = np.mgrid[y0:y1, x0:x1]
    d = np.hypot(xx - uv[0], yy - uv[1])
    inner = m & (d < 0.6 * radius)
    outer = ~m & (d > 1.25 * radius) & (d < 1.6 * radius)
    if np.count_nonzero(inner) < 6 or np.count_nonzero(outer) < 12:
        return None
    mu_in = np.median(win[inner], axis=0)
    # the surroundings hold two colours as a rule (water and the finger's own body): a pixel on the ball's
    # edge is a blend of the ball and whichever of them it borders, so it is placed on that line
    ring = win[outer]
    if len(ring) >= 24:
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 1.0)
        _, _, centres = cv2.kmeans(ring, 2, None, crit, 1, cv2.KMEANS_PP_CENTERS)
        outs = centres
    else:
        outs = np.median(ring, axis=0)[None]
    axes = mu_in[None, :] - outs  # (k, 3)
    norms = np.einsum("kc,kc->k", axes, axes)
    if float(np.sqrt(norms.min())) < min_contrast:
        outs = np.median(ring, axis=0)[None]
        axes = mu_in[None, :] - outs
        norms = np.einsum("kc,kc->k", axes, axes)
        if float(np.sqrt(norms[0])) < min_contrast:
            return None
    rel = win[None] - outs[:, None, None, :]  # (k, H, W, 3)
    alpha = np.einsum("khwc,kc->khw", rel, axes) / norms[:, None, None]
    resid = np.einsum("khwc,khwc->khw", rel, rel) - alpha * alpha * norms[:, None, None]
    best = np.argmin(resid, axis=0)
    s = np.take_along_axis(alpha, best[None], axis=0)[0]
    local = (s > 0.5).astype(np.uint8)
    contours, _ = cv2.findContours(local, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = [c.reshape(-1, 2) for c in contours if len(c) >= 8]
    if not pts:
        return None
    points = np.vstack(pts).astype(float) + np.array([x0, y0], float)
    c, support = fit_disk(points, radius - 0.5, np.asarray(uv, float))
    if not np.all(np.isfinite(c)):
        return None
    return c, support
