"""Full-resolution refinement of learned fingertips: a local colour split, then the fixed-radius fit.

The models see each view at about a third of its resolution, so a ball's centre from their masks is good
to a few tenths of a pixel of the full view, not the hundredths the colour detector reaches on a clean
frame. Around each tip the models found, the ball's own colour and its surroundings' colours are read
from the frame itself (inside the model's ball mask near its outline, and just outside it; the outside
as its three main colours: water, the finger's body and its darker rim), every pixel of a small window
is placed on the line between the ball's colour and the surrounding colour that explains it best, and
the half-way contour is fitted with the fixed-radius circle fit of :func:`vision.detect.fit_disk`.
Because all the colours come from the frame, a colour cast, turbidity or a lighting drift moves them
together and the split still holds, where fixed HSV thresholds fail.

The circle's radius is the one the frame's whole balls show (:func:`vision.detect.outline_offset`), and a
whole ball's centre is its outline's centroid. In a pinhole view the balls' radii differ with their
depth, and each window is sized, split and fitted with its own ball's radius (:func:`refine_balls`'
``radius_range``): the depth of the model's mask sizes the window and the colour rings, and a ball whose
split outline is whole is fitted with its area's radius. The fit is local: where it finds little of the
circle (a ball half hidden behind a finger, whose keypoint marks the middle of its visible part), it is
tried again from six seeds around the keypoint on the same outline, which costs no second pass over the
pixels.

All tips of a frame are refined together (:func:`refine_balls`): their windows are stacked into one
array and the per-pixel loops are compiled (numba, cached on disk; :func:`warm_up`), so the per-tip
work is a handful of array operations shared by the ~30 tips of a frame; the circles are fitted
together by :func:`vision.detect.fit_disks`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from vision.detect import fit_disks, looks_whole, outline_offset, refit_partial


@njit(cache=True, nogil=True)
def _hist_median(hist: np.ndarray, n: int) -> float:
    """The median of ``n`` grey levels from their counts ``hist`` (256,), as np.median takes it (the mean
    of the two middle values of an even count); 0 when ``n`` is 0."""
    if n == 0:
        return 0.0
    lo_rank, hi_rank = (n - 1) // 2, n // 2
    seen = 0
    lo = -1
    for v in range(256):
        seen += hist[v]
        if lo < 0 and seen > lo_rank:
            lo = v
        if seen > hi_rank:
            return 0.5 * (lo + v)
    return float(lo)


@njit(cache=True, nogil=True)
def _ring_kernel(
    win8: np.ndarray,
    mask: np.ndarray,
    valid: np.ndarray,
    origin: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    ok: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The colour statistics of each window's rings around its coarse centre ``uv`` (T, 2): the inner
    ring 0.75..0.92 ``radius`` (T,) float32 inside the model's ball ``mask``, the outer 1.25..1.6 radii
    outside it (``valid`` pixels of windows ``ok``; ``win8`` (T, 3, side, side) at ``origin`` (T, 2)).
    Returns their pixel counts (T,) each, per-channel medians (T, 3) each (as np.median; 0 where
    empty), and the outer ring's pixels at even window rows and columns (T, 3, P) float32 with a 0/1
    ``weight`` (T, P) (P the most any window has), for the clustering. Distances in float32."""
    t_n, _, side, _ = win8.shape
    n_in = np.zeros(t_n, np.int64)
    n_out = np.zeros(t_n, np.int64)
    mu_in = np.zeros((t_n, 3))
    mu_out = np.zeros((t_n, 3))
    half = (side + 1) // 2
    pts = np.zeros((t_n, 3, half * half), np.float32)
    weight = np.zeros((t_n, half * half), np.float32)
    hist_in = np.zeros((3, 256), np.int64)  # grey-level counts: medians without sorting
    hist_out = np.zeros((3, 256), np.int64)
    most = 1
    for t in range(t_n):
        if not ok[t]:
            continue
        r2 = radius[t] * radius[t]
        lo_in, hi_in = np.float32(0.5625) * r2, np.float32(0.8464) * r2
        lo_out, hi_out = np.float32(1.5625) * r2, np.float32(2.56) * r2
        hist_in[:] = 0
        hist_out[:] = 0
        a, b, m = 0, 0, 0
        for y in range(side):
            dy = np.float32(origin[t, 1] + y - uv[t, 1])
            for x in range(side):
                if not valid[t, y, x]:
                    continue
                dx = np.float32(origin[t, 0] + x - uv[t, 0])
                d2 = dy * dy + dx * dx
                if mask[t, y, x]:
                    if lo_in <= d2 < hi_in:
                        for c in range(3):
                            hist_in[c, win8[t, c, y, x]] += 1
                        a += 1
                elif lo_out < d2 < hi_out:
                    for c in range(3):
                        hist_out[c, win8[t, c, y, x]] += 1
                    b += 1
                    if y % 2 == 0 and x % 2 == 0:
                        for c in range(3):
                            pts[t, c, m] = win8[t, c, y, x]
                        weight[t, m] = 1.0
                        m += 1
        n_in[t], n_out[t] = a, b
        most = max(most, m)
        for c in range(3):
            mu_in[t, c] = _hist_median(hist_in[c], a)
            mu_out[t, c] = _hist_median(hist_out[c], b)
    return n_in, n_out, mu_in, mu_out, pts[:, :, :most].copy(), weight[:, :most].copy()


@njit(cache=True, nogil=True)
def _k_means(pts: np.ndarray, weight: np.ndarray, k: int, iters: int = 10) -> np.ndarray:
    """``k`` colour clusters (T, k, 3) of each window's weighted pixels ``pts`` (T, 3, P), ``weight``
    (T, P) 0/1, by Lloyd's k-means from a farthest-point start (the first centre the pixel farthest from
    the mean, each next the one farthest from those chosen; deterministic), stopping when no centre
    moves by a grey level. Compiled: a window holds a few dozen pixels, and numpy's per-call overhead
    cost ten times the arithmetic."""
    t_n, _, p_n = pts.shape
    out = np.zeros((t_n, k, 3))
    near = np.zeros(p_n, np.int64)
    for t in range(t_n):
        n = 0.0
        mean = np.zeros(3)
        for p in range(p_n):
            if weight[t, p] > 0:
                n += 1.0
                for ch in range(3):
                    mean[ch] += pts[t, ch, p]
        if n == 0:
            continue
        mean /= n
        c = np.zeros((k, 3))
        dmin = np.full(p_n, np.inf)
        ref = mean.copy()
        for j in range(k):
            best, best_p = -1.0, 0
            for p in range(p_n):
                if weight[t, p] <= 0:
                    continue
                d = 0.0
                for ch in range(3):
                    e = pts[t, ch, p] - ref[ch]
                    d += e * e
                if j == 0:
                    dd = d
                else:
                    dd = min(dmin[p], d)
                    dmin[p] = dd
                if dd > best:
                    best, best_p = dd, p
            for ch in range(3):
                c[j, ch] = pts[t, ch, best_p]
            ref = c[j].copy()
            if j == 0:
                dmin[:] = np.inf
        for _ in range(iters):
            for p in range(p_n):
                best, best_j = np.inf, 0
                for j in range(k):
                    d = 0.0
                    for ch in range(3):
                        e = pts[t, ch, p] - c[j, ch]
                        d += e * e
                    if d < best:
                        best, best_j = d, j
                near[p] = best_j
            sums = np.zeros((k, 3))
            counts = np.zeros(k)
            for p in range(p_n):
                if weight[t, p] > 0:
                    counts[near[p]] += 1.0
                    for ch in range(3):
                        sums[near[p], ch] += pts[t, ch, p]
            moved = 0.0
            for j in range(k):
                if counts[j] > 0:
                    for ch in range(3):
                        v = sums[j, ch] / counts[j]
                        moved = max(moved, abs(v - c[j, ch]))
                        c[j, ch] = v
            if moved < 1.0:
                break
        # element by element: a slice assignment makes numba compile its shape-mismatch error path, ~10 s
        # of the first install's warm-up for this one kernel
        for j in range(k):
            for ch in range(3):
                out[t, j, ch] = c[j, ch]
    return out


@njit(cache=True, nogil=True)
def _split_kernel(
    win8: np.ndarray, affine: np.ndarray, norms: np.ndarray, valid: np.ndarray, ok: np.ndarray
) -> np.ndarray:
    """Each window pixel's side of the colour split, (T, side, side) uint8 1 where ball: per window
    ``affine`` (T, 2K, 4) float32 maps [x, 1] (x a pixel's colour) to (alpha_0..alpha_K−1, c_0..c_K−1)
    for its K lines, ``norms`` (T, K) float32 the lines' squared lengths; the line of least cost
    c_k − norms_k alpha_k² gives the pixel's alpha, ball where it exceeds one half (and the pixel is
    ``valid``, its window ``ok``). In float32, as one matrix product over [x, 1] did it."""
    t_n, _, side, _ = win8.shape
    n_k = norms.shape[1]
    out = np.zeros((t_n, side, side), np.uint8)
    for t in range(t_n):
        if not ok[t]:
            continue
        m = affine[t]
        for y in range(side):
            for x in range(side):
                if not valid[t, y, x]:
                    continue
                b = np.float32(win8[t, 0, y, x])
                g = np.float32(win8[t, 1, y, x])
                r = np.float32(win8[t, 2, y, x])
                best_c = np.float32(np.inf)
                s = np.float32(0.0)
                for k in range(n_k):
                    a = m[k, 0] * b + m[k, 1] * g + m[k, 2] * r + m[k, 3]
                    j = n_k + k
                    c = m[j, 0] * b + m[j, 1] * g + m[j, 2] * r + m[j, 3] - norms[t, k] * (a * a)
                    if c < best_c:
                        best_c, s = c, a
                if s > 0.5:
                    out[t, y, x] = 1
    return out


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernel now instead of on the first frame."""
    _windows(
        [np.zeros((4, 4, 3), np.uint8)[::-1]],
        [np.zeros((4, 4), np.uint8)],
        np.zeros(1, int),
        np.zeros((1, 2), int),
        3,
    )
    one = np.ones((1, 4, 4), np.float32)
    _split_kernel(
        np.zeros((1, 3, 2, 2), np.uint8), one, one[:, 0, :2], np.ones((1, 2, 2), bool), np.ones(1, bool)
    )
    # the rest of the path, on a small ball in water
    crop = np.full((48, 48, 3), (120, 100, 50), np.uint8)
    ball = np.zeros((48, 48), np.uint8)
    cv2.circle(crop, (24, 24), 8, (40, 120, 240), -1)
    cv2.circle(ball, (24, 24), 8, 1, -1)
    refine_balls([crop[::-1]], [ball], np.zeros(1, int), np.array([[24.5, 23.5]]), np.array([8.0]))
    # and as a pinhole view's balls are refined (each its own radius: the mask's depth, its loop)
    refine_balls(
        [crop[::-1]],
        [ball],
        np.zeros(1, int),
        np.array([[24.5, 23.5]]),
        np.array([8.0]),
        radius_range=np.array([[6.0, 10.0]]),
        masks=[ball > 0],
    )


@njit(cache=True, nogil=True)
def _window_kernel(
    crop: np.ndarray,
    ball: np.ndarray,
    tips: np.ndarray,
    origin: np.ndarray,
    win: np.ndarray,
    mask: np.ndarray,
    valid: np.ndarray,
) -> None:
    """Fill the windows ``tips`` (n,) of one view: ``win`` (T, 3, side, side), ``mask`` and ``valid``
    (T, side, side) from its ``crop`` (h, w, 3) uint8 and ``ball`` (h, w) uint8 at ``origin`` (T, 2)."""
    h, w = ball.shape
    side = win.shape[2]
    for t in tips:
        ox, oy = origin[t, 0], origin[t, 1]
        for y in range(max(0, -oy), min(side, h - oy)):
            for x in range(max(0, -ox), min(side, w - ox)):
                for c in range(3):
                    win[t, c, y, x] = crop[oy + y, ox + x, c]
                mask[t, y, x] = ball[oy + y, ox + x] > 0
                valid[t, y, x] = True


def _windows(
    crops: list[np.ndarray], balls: list[np.ndarray], view_of: np.ndarray, origin: np.ndarray, side: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Square windows (T, 3, side, side) uint8 of the crops, (T, side, side) bool of the ball masks, and
    (T, side, side) bool which window pixels lie in the view, at ``origin`` (T, 2) view pixels (x, y);
    outside the view, zeros. One compiled copy per view (a flipped view of the frame is read as it is)."""
    t_n = len(origin)
    win = np.zeros((t_n, 3, side, side), np.uint8)
    mask = np.zeros((t_n, side, side), bool)
    valid = np.zeros((t_n, side, side), bool)
    origin = np.ascontiguousarray(origin, dtype=np.int64)
    for k in set(view_of.tolist()):
        _window_kernel(crops[k], balls[k], np.flatnonzero(view_of == k), origin, win, mask, valid)
    return win, mask, valid


def _contours(
    local: np.ndarray, origin: np.ndarray, min_len: int = 8, whole_len: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outer contours of every window's mask ``local`` (T, side, side) uint8 of at least ``min_len``
    points, in view pixels: points (N, 2) and the window each belongs to (N,); and per window the
    area (px²), centroid x, y (view px), box width, height (px) and the spread (px) of its points'
    distances from the centroid (T, 6) of its largest contour of ``whole_len`` points or more (shorter
    ones cannot be a whole ball's), NaN where it has none.

    One cv2.findContours over the windows stacked with a blank row between them: a contour cannot
    cross the gap, and findContours treats the image edge as blank too, so each window's contours are
    the ones it has alone.
    """
    t_n, side, _ = local.shape
    stack = np.zeros((t_n, side + 1, side), np.uint8)
    stack[:, :side] = local
    cs, _ = cv2.findContours(stack.reshape(-1, side), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts, ids = [], []
    largest = np.full((t_n, 6), np.nan)
    kept: dict[int, np.ndarray] = {}  # each window's largest contour (N, 2) view px
    for c in cs:
        if len(c) < min_len:
            continue
        t = int(c[0, 0, 1]) // (side + 1)
        shift = np.array([0, t * (side + 1)]) - origin[t]
        m = cv2.moments(c) if len(c) >= whole_len else None
        if m is not None and m["m00"] > 0 and not m["m00"] <= largest[t, 0]:
            _, _, bw, bh = cv2.boundingRect(c)
            cx, cy = m["m10"] / m["m00"] - shift[0], m["m01"] / m["m00"] - shift[1]
            largest[t, :5] = (m["m00"], cx, cy, bw, bh)
            kept[t] = c.reshape(-1, 2) - shift
        pts.append(c.reshape(-1, 2) - shift)
        ids.append(np.full(len(c), t))
    for t, c in kept.items():
        d = np.hypot(c[:, 0] - largest[t, 1], c[:, 1] - largest[t, 2])
        largest[t, 5] = d.max() - d.min()
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, int), largest
    order = np.argsort(np.concatenate(ids), kind="stable")
    return np.vstack(pts).astype(float)[order], np.concatenate(ids)[order], largest


_N_SURROUNDINGS = 3  # colours around a ball: water, the finger's body, its rim
_HEXAGON = np.stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)], axis=1)  # (6, 2)


def _surroundings(
    win8: np.ndarray,
    mask: np.ndarray,
    valid: np.ndarray,
    origin: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    ok: np.ndarray,
    min_contrast: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window (T of them) the ball's colour ``mu_in`` (T, 3) and its surroundings' colours ``outs``
    (T, K, 3), K = ``_N_SURROUNDINGS``; ``ok`` (T,) bool is narrowed in place to the windows with rings
    enough and a contrast of ``min_contrast`` grey levels or more between the ball and its first
    surrounding colour."""
    # the ball's colour where it meets its surroundings: a ball is shaded darker toward its outline, and
    # a split against its lit middle put the edge deeper into the ball where the surroundings are dark
    # (water) than where they are bright (the finger), pulling every centre toward its finger by
    # ~0.1 px; the ring from 0.75 to 0.92 radii (around the keypoint, inside the model's ball mask) is
    # the shade an edge pixel blends with (a ring from 0.6 radii still held some of the lit middle: the
    # tips' median error was 0.060 mm with it and 0.054 without, `softhand eval-vision --detector
    # learned`).
    # The surroundings: the ring from 1.25 to 1.6 radii outside the model's ball mask.
    n_in, n_out, mu_in, mu_out, pts, weight = _ring_kernel(
        win8, mask, valid, origin, uv, radius.astype(np.float32), ok
    )
    ok &= (n_in >= 6) & (n_out >= 12)
    # the surroundings hold three colours as a rule (water, the finger's body and its darker rim): a
    # pixel on the ball's edge is a blend of the ball and whichever of them it borders, so it is placed
    # on that line (with two, water and body, the rim's blends fell short of the split and the tips
    # were 0.047 mm off in 3D (median) rather than 0.039, `softhand eval-vision --detector learned`)
    clustered = ok & (n_out >= 24)
    outs = _k_means(pts, weight, _N_SURROUNDINGS)  # of every other pixel of the ring: enough for colours
    axes = mu_in[:, None] - outs
    norms = np.einsum("tkc,tkc->tk", axes, axes)
    low = ok & (~clustered | (np.sqrt(norms.min(axis=1)) < min_contrast))
    outs[low] = mu_out[low, None]  # a thin ring, or a weak contrast with one of its colours: its median
    axes = mu_in[:, None] - outs
    ok &= np.sqrt(np.einsum("tkc,tkc->tk", axes, axes)[:, 0]) >= min_contrast
    return mu_in, outs, ok


def _split_lines(mu_in: np.ndarray, outs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lines from each surrounding colour ``outs`` (T, K, 3) to the ball's ``mu_in`` (T, 3), as the
    affine maps (T, 2K, 4) the split kernel applies to [x, 1], and their squared lengths (T, K) (1 where
    a line has none)."""
    axes = mu_in[:, None] - outs
    norms = np.einsum("tkc,tkc->tk", axes, axes)
    norms = np.where(norms > 0, norms, 1.0)
    # per pixel x and line k (surrounding colour k → ball colour): its place on the line, alpha_k, and
    # the squared distance off the line, |x − out_k|² − alpha_k² |axis_k|², of which |x|² is common to
    # all lines and drops out of the choice. Both are affine in x: one product with [x, 1] gives
    # alpha_k and c_k = |out_k|² − 2 out_k·x.
    n_k = outs.shape[1]
    affine = np.zeros((len(outs), 2 * n_k, 4))
    affine[:, :n_k, :3] = axes / norms[..., None]
    affine[:, :n_k, 3] = -np.einsum("tkc,tkc->tk", outs, axes) / norms
    affine[:, n_k:, :3] = -2.0 * outs
    affine[:, n_k:, 3] = np.einsum("tkc,tkc->tk", outs, outs)
    return affine, norms


def _retry_weak(
    per_tip: list[np.ndarray],
    centres: np.ndarray,
    support: np.ndarray,
    fit_r: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    weak: np.ndarray,
) -> None:
    """Fit the tips ``weak`` (W,) indices again from six seeds half a radius around their keypoints
    ``uv`` (T, 2) px, on the same outlines ``per_tip``, and keep the best supported fit in ``centres``
    (T, 2) and ``support`` (T,) in place where it beats the first one."""
    ring = 0.5 * radius[weak, None, None] * _HEXAGON[None]  # (W, 6, 2)
    seeds = (uv[weak, None, :] + ring).reshape(-1, 2)
    owner = np.repeat(weak, len(_HEXAGON))
    c6, s6 = fit_disks([per_tip[t] for t in owner.tolist()], fit_r[owner], seeds)
    s6 = np.where(np.all(np.isfinite(c6), axis=1), s6, -1.0).reshape(len(weak), -1)
    best = np.argmax(s6, axis=1)
    better = s6[np.arange(len(weak)), best] > np.nan_to_num(support[weak], nan=-1.0)
    take = weak[better]
    centres[take] = c6.reshape(len(weak), -1, 2)[better, best[better]]
    support[take] = s6[better, best[better]]


@njit(cache=True, nogil=True)
def _deepest_kernel(
    depth: np.ndarray, x0: int, y0: int, uv: np.ndarray, reach: np.ndarray, tips: np.ndarray, out: np.ndarray
) -> None:
    """For each tip of ``tips`` (n,) the largest of ``depth`` (h, w) (its pixel (0, 0) the view's
    (``x0``, ``y0``)) within ``reach`` (T,) px of its ``uv`` (T, 2) view px, into ``out`` (T,) (0 where
    none)."""
    h, w = depth.shape
    for t in tips:
        best = 0.0
        r = reach[t]
        cx, cy = uv[t, 0] - x0, uv[t, 1] - y0
        for y in range(max(0, int(cy - r)), min(h, int(cy + r) + 2)):
            dy = y - cy
            for x in range(max(0, int(cx - r)), min(w, int(cx + r) + 2)):
                dx = x - cx
                if dx * dx + dy * dy <= r * r and depth[y, x] > best:
                    best = depth[y, x]
        out[t] = best


def _mask_radii(
    balls: list[np.ndarray], view_of: np.ndarray, uv: np.ndarray, radius: np.ndarray, radius_range: np.ndarray
) -> np.ndarray:
    """Each tip's ball radius (T,) px as the model's ball mask shows it (``balls`` (h, w) uint8 per view,
    flipped-view px): its deepest point (the distance to the mask's edge, :func:`cv2.distanceTransform`)
    within a ``radius`` (T,) of the keypoint ``uv`` (T, 2) px of view ``view_of`` (T,), within
    ``radius_range`` (T, 2) (lo, hi) px. A ball seen whole, or beside a neighbour it touches, is as deep
    as its radius (to a pixel: the model's edges; its holes filled); a cap is shallower (the caller
    lifts it). The keypoint of a ball can lie far off its centre (a second peak on it, a ball the peaks
    missed), hence the reach.

    It sizes the colour split's windows and rings (:func:`_surroundings`) before the split exists: a
    ball of a pinhole view can be 1.3 times the view's radius at the hand's origin, and rings of that
    radius sample its lit middle as its edge and its blurred edge as its surroundings."""
    out = np.zeros(len(uv))
    for k in set(view_of.tolist()):
        tips = np.flatnonzero(view_of == k)
        # the box of the view's keypoints and their reach, framed by a pixel of blank (the transform
        # takes what lies beyond the image for the mask, not for its edge)
        h, w = balls[k].shape
        reach = 1.6 * radius_range[tips, 1].max() + 2.0
        x0 = max(0, int(uv[tips, 0].min() - reach))
        y0 = max(0, int(uv[tips, 1].min() - reach))
        x1 = min(w, int(uv[tips, 0].max() + reach) + 2)
        y1 = min(h, int(uv[tips, 1].max() + reach) + 2)
        if x1 <= x0 or y1 <= y0:
            continue
        box = cv2.copyMakeBorder(balls[k][y0:y1, x0:x1], 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        # the mask's holes filled (a ball's highlight can read as not ball): the depth is to its outline
        outlines, _ = cv2.findContours(box, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(box, outlines, -1, 1, -1)
        # the 5×5 chamfer's distances are good to 2 % (a radius to a third of a pixel), at a fifth of
        # the exact transform's cost
        depth = cv2.distanceTransform(box, cv2.DIST_L2, 5)
        _deepest_kernel(depth, x0 - 1, y0 - 1, uv, radius, tips, out)
    return np.clip(out, radius_range[:, 0], radius_range[:, 1])


#: the most (px) a whole ball's outline points' distances from its centroid may spread where the balls'
#: radii differ (:func:`_ball_radii`; the colour detector's test of a round blob): a split that leaks
#: into a shaded finger beside the ball can still have a ball's area and box, and its centroid and area
#: put the ball 2–3 px off
ROUND_PX = 2.0


def _ball_radii(
    largest: np.ndarray,
    radius: np.ndarray,
    nominal: np.ndarray,
    radius_range: np.ndarray,
    view_of: np.ndarray,
) -> np.ndarray:
    """Each window's ball radius (T,) px to fit it with, where the balls' radii differ (within
    ``radius_range`` (T, 2) (lo, hi) px): a ball whose split outline (``largest`` (T, 6), each window's
    largest: area px², centroid, box width and height px, spread px; NaN where none) looks whole (its
    box the diameter of its area's circle, its outline round about its centroid), the radius of its
    area (as the colour detector takes a whole blob's, :func:`vision.detect.blob_radius`); any other,
    the model mask's depth ``radius`` (T,) (:func:`_mask_radii`) but no less than the median radius of
    the whole balls of its view (``view_of`` (T,)), or without any, ``nominal`` (T,), the view's radius
    at the hand's origin. A cap's depth falls short of its radius, and its width, or a window's
    largest outline, can be two or three balls that overlap: fitted with those,
    the caps' first centres were off by 2–5 px (median) rather than 1.1–1.2 px, and more tips were
    paired wrongly (`softhand eval-vision --camera pinhole --detector learned`, 200 frames); with the
    view's whole balls' radius rather than the view's, θ's median error was 0.129° rather than
    0.147°, its p95 1.19° rather than 1.41° (the caps cut out of the body with their own size)."""
    lo, hi = radius_range[:, 0], radius_range[:, 1]
    area, _, _, bw, bh, spread = largest.T
    # the outline runs through its edge pixels' centres: its area is a circle's half a pixel smaller
    outline_r = np.sqrt(area / np.pi)
    with np.errstate(invalid="ignore"):
        whole = looks_whole(area, bw, bh, outline_r) & (spread < ROUND_PX)
    whole_r = np.clip(outline_r + 0.5, lo, hi)
    # the hand is compact: a view's balls lie at about one depth, and its whole balls' radius is a
    # better guess for its caps than the view's at the hand's origin (0.85–1.3 times off)
    nominal = nominal.copy()
    for k in set(view_of[whole].tolist()):
        nominal[view_of == k] = np.median(whole_r[whole & (view_of == k)])
    return np.where(whole, whole_r, np.clip(np.maximum(radius, nominal), lo, hi))


def _fit_outlines(
    local: np.ndarray,
    origin: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    ok: np.ndarray,
    retry_below: float,
    radius_range: np.ndarray | None = None,
    nominal: np.ndarray | None = None,
    view_of: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Circles fitted to the split windows' outlines ``local`` (T, side, side) uint8: centres (T, 2) view
    px, support (T,) and each ball's radius (T,) px (``radius``, or where the balls' radii differ
    within ``radius_range``, :func:`_ball_radii`'s with the views' ``nominal`` radii, ``view_of`` (T,)
    each window's view; the circle fitted
    was that less half a pixel, plus the outlines' offset where the balls share one radius); ``ok``
    (T,) is narrowed in place to the windows with an outline."""
    t_n = len(uv)
    least = radius if radius_range is None else radius_range[:, 0]
    # a whole ball's outline has about 5.6 points per radius pixel (8-connected steps round a circle)
    points, ids, largest = _contours(local, origin, whole_len=int(4.5 * least.min()))
    counts = np.bincount(ids, minlength=t_n)
    ok &= counts > 0
    per_tip = np.split(points, np.cumsum(counts)[:-1])
    if radius_range is not None:
        radius = _ball_radii(largest, radius, nominal, radius_range, view_of)
    fit_r = radius - 0.5  # a mask's outline runs through its edge pixels' centres, half a pixel in
    centres, support = fit_disks(per_tip, fit_r, uv)
    if radius_range is None:
        # the whole balls of the frame tell where its outlines really lie (outline_offset): the partial
        # ones are fitted again with that radius (where each ball has its own radius there is no
        # common one to measure)
        off = outline_offset(per_tip, centres, fit_r, np.where(ok, support, 0.0))
        refit_partial(per_tip, centres, support, fit_r, off)
        fit_r = fit_r + off
    # the fit is local, and a ball its finger or a neighbour half hides has its visible part's middle
    # (where a keypoint lands) up to ~0.6 radii from its centre: where the fit from the keypoint finds
    # little of the circle, it is tried again on the same outline from six points half a radius
    # around the keypoint, and the best supported fit kept
    weak = np.flatnonzero(ok & ~(support >= retry_below))
    if len(weak) and retry_below > 0:
        _retry_weak(per_tip, centres, support, fit_r, uv, radius, weak)
    # a whole ball is its outline's centroid, as the colour detector takes it: a circle fitted to the
    # outline's pixel steps wanders by a few hundredths of a pixel more (tips' median error in 3D
    # 0.048 → 0.047 mm over three seeds, `softhand eval-vision --detector learned`)
    area, cx, cy, bw, bh, spread = largest.T
    whole = ok & looks_whole(area, bw, bh, fit_r) & (np.hypot(cx - centres[:, 0], cy - centres[:, 1]) < 1.0)
    if radius_range is not None:
        with np.errstate(invalid="ignore"):
            whole &= spread < ROUND_PX
    centres[whole] = np.stack([cx[whole], cy[whole]], axis=1)
    return centres, support, radius


@dataclass(frozen=True)
class Refined:
    """The full-resolution refinement of a frame's tips (:func:`refine_balls`), per tip (T of them):
    ``centres`` (T, 2) view px, the fit's ``support`` (T,) 0..1, ``ok`` (T,) bool (a clean split and a
    fit), and each ball's ``radius`` (T,) px: the one given, or where the balls' radii differ the one
    its outline shows (:func:`_ball_radii`)."""

    centres: np.ndarray
    support: np.ndarray
    ok: np.ndarray
    radius: np.ndarray


def _paste_splits(
    masks: list[np.ndarray], local: np.ndarray, origin: np.ndarray, view_of: np.ndarray, ok: np.ndarray
) -> None:
    """Each clean window's colour split ``local`` (T, side, side) uint8 written into its view's ball mask
    ``masks[view_of[t]]`` (h, w) bool at ``origin`` (T, 2) (x, y) view px, in place, window by window in
    order (where two windows overlap, the later one's split stands: both split the same pixels by the
    same kind of colours)."""
    side = local.shape[1]
    for t in np.flatnonzero(ok).tolist():
        mask = masks[int(view_of[t])]
        h, w = mask.shape
        ox, oy = int(origin[t, 0]), int(origin[t, 1])
        x0, y0, x1, y1 = max(0, ox), max(0, oy), min(w, ox + side), min(h, oy + side)
        if x1 > x0 and y1 > y0:
            mask[y0:y1, x0:x1] = local[t, y0 - oy : y1 - oy, x0 - ox : x1 - ox] > 0


def refine_balls(
    crops: list[np.ndarray],
    balls: list[np.ndarray],
    view_of: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    min_contrast: float = 12.0,
    retry_below: float = 0.3,
    radius_range: np.ndarray | None = None,
    masks: list[np.ndarray] | None = None,
) -> Refined:
    """Sub-pixel ball centres near the model's tips, all tips of a frame at once.

    ``crops`` (h, w, 3) uint8 and ``balls`` (h, w) uint8 (the model's ball mask at the same resolution)
    per view, flipped-view pixels; per tip ``view_of`` (T,) the index of its view, ``uv`` (T, 2) its
    coarse centre, ``radius`` (T,) the ball's radius in px. ``ok`` is False where the window has too
    little colour contrast between ball and surroundings (``min_contrast`` grey levels), lies mostly
    outside the view, or shows no contour. A fit with support under ``retry_below`` (0: never) is tried
    again from six seeds half a radius around the coarse centre, and the best supported of the seven
    kept: the centre may then lie up to about 0.6 radii from the coarse one (a half-hidden ball).

    ``radius_range`` (T, 2) (lo, hi) px, where the balls' radii differ (a pinhole view: with depth):
    each ball's window and rings are sized by the radius the model's mask shows (:func:`_mask_radii`),
    and it is fitted with the radius its own outline shows, within its range (:func:`_ball_radii`);
    None: every ball is ``radius``.
    ``masks``, where given, are the views' full-resolution ball masks (h, w) bool, each clean window's
    colour split written into them in place (:func:`_paste_splits`): the ball refit's outlines
    (:mod:`vision.ball_refit`) then follow the frame's pixels near every tip, not the model's coarse edge.
    """
    t_n = len(uv)
    uv = np.asarray(uv, float).reshape(t_n, 2)
    radius = np.array(np.broadcast_to(np.asarray(radius, float), (t_n,)))
    view_of = np.asarray(view_of, int)
    if t_n == 0:
        return Refined(uv.copy(), np.zeros(0), np.ones(0, bool), radius)
    nominal = radius
    if radius_range is not None:
        # the windows and rings sized by the ball the model's mask shows, no smaller than 0.9 of the
        # view's radius (a cap's depth falls short of its ball's radius)
        depth = _mask_radii(balls, view_of, uv, radius, radius_range)
        radius = np.clip(np.maximum(depth, 0.9 * nominal), radius_range[:, 0], radius_range[:, 1])
    reach = int(np.ceil(1.6 * radius.max())) + 2
    side = 2 * reach + 1
    origin = uv.astype(int) - reach  # window pixel (0, 0) in view pixels (x, y)
    win8, mask, valid = _windows(crops, balls, view_of, origin, side)
    span = valid.any(axis=1).sum(axis=1), valid.any(axis=2).sum(axis=1)  # columns, rows in the view
    ok = (span[0] >= 8) & (span[1] >= 8)
    mu_in, outs, ok = _surroundings(win8, mask, valid, origin, uv, radius, ok, min_contrast)
    affine, norms = _split_lines(mu_in, outs)
    local = _split_kernel(win8, affine.astype(np.float32), norms.astype(np.float32), valid, ok)
    if masks is not None:
        _paste_splits(masks, local, origin, view_of, ok)
    centres, support, fitted_r = _fit_outlines(
        local, origin, uv, radius, ok, retry_below, radius_range, nominal, view_of
    )
    ok &= np.all(np.isfinite(centres), axis=1)
    return Refined(centres, support, ok, fitted_r)
