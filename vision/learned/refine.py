"""Full-resolution refinement of learned fingertips: a local two-colour split, then the fixed-radius fit.

The models see each view at about a third of its resolution, so a ball's centre from their masks is good
to a few tenths of a pixel of the full view, not the hundredths the colour detector reaches on a clean
frame. Around each tip the models found, the ball's own colour and its surroundings' colour are read
from the frame itself (inside and just outside the model's ball mask; the outside as its two main
colours, water and the finger's body), every pixel of a small window is placed on the line between the
ball's colour and the surrounding colour that explains it best, and the half-way contour is fitted with
the fixed-radius circle fit of :func:`vision.detect.fit_disk`. Because both colours come from the
frame, a colour cast, turbidity or a lighting drift moves them together and the split still holds, where
fixed HSV thresholds fail.

All tips of a frame are refined together (:func:`refine_tips`): their windows are stacked into one
array, so the per-tip work is a handful of array operations shared by the ~30 tips of a frame instead
of ~60 small numpy calls per tip (which cost more than the arithmetic). :func:`fit_disks` is the same
batching of :func:`vision.detect.fit_disk`.
"""

from __future__ import annotations

import cv2
import numpy as np

#: The Tukey band (px) and angular bins of :func:`vision.detect.fit_disk`, which :func:`fit_disks` mirrors.
_BAND = 4.5
_BINS = 64
_MAX_POINTS = 120


def fit_disks(
    points: list[np.ndarray], radius: np.ndarray, seeds: np.ndarray, iters: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`vision.detect.fit_disk` for many circles at once: the same robust fixed-radius fit.

    ``points`` one contour (n_t, 2) per circle, ``radius`` (T,) px, ``seeds`` (T, 2). Returns centres
    (T, 2) and the perimeter share supported (T,) 0..1 (the seed and 0 where fewer than 5 points lie
    near the seed's circle).
    """
    t_n = len(points)
    radius = np.broadcast_to(np.asarray(radius, float), (t_n,))
    seeds = np.array(seeds, float).reshape(t_n, 2)
    px = np.zeros((t_n, _MAX_POINTS))
    py = np.zeros((t_n, _MAX_POINTS))
    valid = np.zeros((t_n, _MAX_POINTS), bool)
    for t, p in enumerate(points):
        if len(p) < 5:
            continue
        d = p - seeds[t]
        near = p[np.abs(np.sqrt(np.einsum("ij,ij->i", d, d)) - radius[t]) < max(4.0, 0.6 * radius[t])]
        if len(near) < 5:
            continue
        if len(near) > _MAX_POINTS:  # the fit needs the shape, not every contour pixel
            near = near[:: int(np.ceil(len(near) / _MAX_POINTS))]
        px[t, : len(near)] = near[:, 0]
        py[t, : len(near)] = near[:, 1]
        valid[t, : len(near)] = True
    fitted = valid.any(axis=1)
    active = fitted.copy()
    cx, cy = seeds[:, :1].copy(), seeds[:, 1:].copy()  # (T, 1)
    r = radius[:, None]
    for _ in range(iters):
        if not active.any():
            break
        dx, dy = px - cx, py - cy
        dist = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
        res = dist - r
        u = res / _BAND
        w = np.where((np.abs(u) < 1.0) & valid, (1.0 - u * u) ** 2, 0.0)
        active &= w.sum(axis=1) >= 5
        jx, jy = dx / dist, dy / dist  # −∂res/∂c
        a00 = (w * jx * jx).sum(axis=1)
        a01 = (w * jx * jy).sum(axis=1)
        a11 = (w * jy * jy).sum(axis=1)
        g0 = (w * jx * res).sum(axis=1)
        g1 = (w * jy * res).sum(axis=1)
        det = a00 * a11 - a01 * a01
        active &= np.abs(det) >= 1e-9
        safe = np.where(active, det, 1.0)
        sx = np.where(active, (a11 * g0 - a01 * g1) / safe, 0.0)
        sy = np.where(active, (a00 * g1 - a01 * g0) / safe, 0.0)
        cx, cy = cx + sx[:, None], cy + sy[:, None]
        active &= sx * sx + sy * sy >= 1e-4
    dx, dy = px - cx, py - cy
    inl = valid & (np.abs(np.sqrt(dx * dx + dy * dy) - r) < 1.0)
    # perimeter share: angular coverage of the inliers in 64 bins
    bins = ((np.arctan2(dy, dx) + np.pi) * (_BINS / (2 * np.pi))).astype(int) % _BINS
    covered = np.zeros((t_n, _BINS), bool)
    ti, pi = np.nonzero(inl)
    covered[ti, bins[ti, pi]] = True
    support = np.where(fitted, covered.sum(axis=1) / _BINS, 0.0)
    return np.concatenate([cx, cy], axis=1), support


def _segment_median(values: np.ndarray, ids: np.ndarray, n: int) -> np.ndarray:
    """Per-segment median (n, C) of ``values`` (N, C) grey levels 0..255, ``ids`` (N,) sorted segment of
    each row (as np.median: the mean of the two middle values of an even count). Empty segments: 0."""
    counts = np.bincount(ids, minlength=n)
    if len(values) == 0:
        return np.zeros((n, values.shape[1]))
    # one sort per channel orders by segment, then by value: the key keeps the segment in its high part
    keys = np.sort(ids[:, None] * 512.0 + values, axis=0)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    nz = counts > 0
    lo = (starts + (counts - 1) // 2)[nz]
    hi = (starts + counts // 2)[nz]
    out = np.zeros((n, values.shape[1]))
    base = np.arange(n)[nz, None] * 512.0
    out[nz] = 0.5 * (keys[lo] + keys[hi]) - base
    return out


def _two_means(pts: np.ndarray, weight: np.ndarray, iters: int = 10) -> np.ndarray:
    """Two colour clusters (T, 2, 3) of each window's weighted pixels ``pts`` (T, 3, P), ``weight``
    (T, P) 0/1, by Lloyd's k-means from a farthest-point start (deterministic), stopping when no centre
    moves by a grey level."""
    rows = np.arange(len(pts))
    n = np.maximum(weight.sum(axis=1), 1.0)[:, None]
    total = np.matmul(pts, weight[:, :, None])[..., 0]  # (T, 3)

    def farthest(ref: np.ndarray) -> np.ndarray:
        d = pts - ref[:, :, None]
        dd = np.where(weight > 0, (d * d).sum(axis=1), -1.0)
        return pts[rows, :, np.argmax(dd, axis=1)]

    a = farthest(total / n)
    b = farthest(a)
    for _ in range(iters):
        # nearer to b than to a  ⇔  x·(b − a) > (|b|² − |a|²) / 2
        side = np.matmul((b - a)[:, None, :], pts)[:, 0]
        half = 0.5 * ((b * b).sum(axis=1) - (a * a).sum(axis=1))
        wb = weight * (side > half[:, None])
        nb = wb.sum(axis=1)[:, None]
        sb = np.matmul(pts, wb[:, :, None])[..., 0]
        new_b = np.where(nb > 0, sb / np.maximum(nb, 1.0), b)
        new_a = np.where(n - nb > 0, (total - sb) / np.maximum(n - nb, 1.0), a)
        moved = max(np.abs(new_a - a).max(), np.abs(new_b - b).max())
        a, b = new_a, new_b
        if moved < 1.0:
            break
    return np.stack([a, b], axis=1)


def refine_tips(
    crops: list[np.ndarray],
    balls: list[np.ndarray],
    view_of: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    min_contrast: float = 12.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel ball centres near the model's tips, all tips of a frame at once.

    ``crops`` (h, w, 3) uint8 and ``balls`` (h, w) uint8 (the model's ball mask at the same resolution)
    per view, flipped-view pixels; per tip ``view_of`` (T,) the index of its view, ``uv`` (T, 2) its
    coarse centre, ``radius`` (T,) the ball's radius in px. Returns centres (T, 2), contour support
    (T,) 0..1 and ``ok`` (T,) bool: False where the window has too little colour contrast between ball
    and surroundings (``min_contrast`` grey levels), lies mostly outside the view, or shows no contour.
    """
    t_n = len(uv)
    uv = np.asarray(uv, float).reshape(t_n, 2)
    radius = np.broadcast_to(np.asarray(radius, float), (t_n,))
    ok = np.ones(t_n, bool)
    if t_n == 0:
        return uv.copy(), np.zeros(0), ok
    reach = int(np.ceil(1.6 * radius.max())) + 2
    side = 2 * reach + 1
    win8 = np.zeros((t_n, side, side, 3), np.uint8)
    mask = np.zeros((t_n, side, side), bool)
    valid = np.zeros((t_n, side, side), bool)
    origin = np.zeros((t_n, 2), int)  # window pixel (0, 0) in view pixels (x, y)
    for t in range(t_n):
        crop, ball = crops[view_of[t]], balls[view_of[t]]
        h, w = ball.shape
        ox, oy = int(uv[t, 0]) - reach, int(uv[t, 1]) - reach
        origin[t] = ox, oy
        x0, x1 = max(0, ox), min(w, ox + side)
        y0, y1 = max(0, oy), min(h, oy + side)
        if x1 - x0 < 8 or y1 - y0 < 8:
            ok[t] = False
            continue
        sy, sx = slice(y0 - oy, y1 - oy), slice(x0 - ox, x1 - ox)
        win8[t, sy, sx] = crop[y0:y1, x0:x1]
        mask[t, sy, sx] = ball[y0:y1, x0:x1] > 0
        valid[t, sy, sx] = True
    win = win8.astype(np.float32)
    steps = np.arange(side, dtype=float)
    dx = origin[:, :1] + steps[None] - uv[:, :1]  # (T, side)
    dy = origin[:, 1:] + steps[None] - uv[:, 1:]
    d2 = dy[:, :, None] ** 2 + dx[:, None, :] ** 2
    r2 = (radius * radius)[:, None, None]
    inner = mask & valid & (d2 < 0.36 * r2)
    outer = ~mask & valid & (d2 > 1.5625 * r2) & (d2 < 2.56 * r2)
    n_in = inner.sum(axis=(1, 2))
    n_out = outer.sum(axis=(1, 2))
    ok &= (n_in >= 6) & (n_out >= 12)
    inner &= ok[:, None, None]
    outer &= ok[:, None, None]
    ti, yi, xi = np.nonzero(inner)
    mu_in = _segment_median(win[ti, yi, xi].astype(float), ti, t_n)
    # the surroundings hold two colours as a rule (water and the finger's own body): a pixel on the ball's
    # edge is a blend of the ball and whichever of them it borders, so it is placed on that line
    outs = np.zeros((t_n, 2, 3))
    two = ok & (n_out >= 24)
    if two.any():  # clustered on every other pixel of the ring: the colours need no more
        sub = win[two, ::2, ::2].reshape(int(two.sum()), -1, 3).transpose(0, 2, 1)
        outs[two] = _two_means(sub, outer[two, ::2, ::2].reshape(len(sub), -1).astype(np.float32))
    axes = mu_in[:, None] - outs
    norms = np.einsum("tkc,tkc->tk", axes, axes)
    low = ok & (~two | (np.sqrt(norms.min(axis=1)) < min_contrast))
    if low.any():  # a thin ring, or a weak contrast with one of its colours: the ring's median colour
        to, yo, xo = np.nonzero(outer & low[:, None, None])
        outs[low] = _segment_median(win[to, yo, xo].astype(float), to, t_n)[low, None]
    axes = mu_in[:, None] - outs
    norms = np.einsum("tkc,tkc->tk", axes, axes)
    ok &= np.sqrt(norms[:, 0]) >= min_contrast
    norms = np.where(norms > 0, norms, 1.0)
    # per pixel and line k (surrounding colour k → ball colour): its place on the line, alpha, and the
    # squared distance off the line, |x − out_k|² − alpha² |axis_k|², of which |x|² is common to both
    # lines and drops out of the choice
    proj = np.concatenate([axes, outs], axis=1).astype(np.float32)  # (T, 4, 3)
    dots = np.matmul(proj, win.reshape(t_n, -1, 3).transpose(0, 2, 1))  # (T, 4, side²)
    out_axis = np.einsum("tkc,tkc->tk", outs, axes).astype(np.float32)[:, :, None]
    out_sq = np.einsum("tkc,tkc->tk", outs, outs).astype(np.float32)[:, :, None]
    n32 = norms.astype(np.float32)[:, :, None]
    alpha = (dots[:, :2] - out_axis) / n32
    cost = out_sq - 2.0 * dots[:, 2:] - alpha * alpha * n32
    s = np.where(cost[:, 1] < cost[:, 0], alpha[:, 1], alpha[:, 0])
    local = ((s > 0.5).reshape(t_n, side, side) & valid).astype(np.uint8)
    contours: list[np.ndarray] = []
    for t in range(t_n):
        pts = np.zeros((0, 2))
        if ok[t]:
            cs, _ = cv2.findContours(local[t], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            kept = [c.reshape(-1, 2) for c in cs if len(c) >= 8]
            if kept:
                pts = np.vstack(kept).astype(float) + origin[t]
            else:
                ok[t] = False
        contours.append(pts)
    centres, support = fit_disks(contours, radius - 0.5, uv)
    ok &= np.all(np.isfinite(centres), axis=1)
    return centres, support, ok
