"""Full-resolution refinement of learned fingertips: a local two-colour split, then the fixed-radius fit.

The models see each view at about a third of its resolution, so a ball's centre from their masks is good
to a few tenths of a pixel of the full view, not the hundredths the colour detector reaches on a clean
frame. Around each tip the models found, the ball's own colour and its surroundings' colour are read
from the frame itself (inside the model's ball mask near its outline, and just outside it; the outside
as its two main colours, water and the finger's body), every pixel of a small window is placed on the line between the
ball's colour and the surrounding colour that explains it best, and the half-way contour is fitted with
the fixed-radius circle fit of :func:`vision.detect.fit_disk`. Because both colours come from the
frame, a colour cast, turbidity or a lighting drift moves them together and the split still holds, where
fixed HSV thresholds fail. The fit is local: where it finds little of the circle (a ball half hidden
behind a finger, whose keypoint marks the middle of its visible part), it is tried again from six
seeds around the keypoint on the same outline, which costs no second pass over the pixels.

All tips of a frame are refined together (:func:`refine_tips`): their windows are stacked into one
array, so the per-tip work is a handful of array operations shared by the ~30 tips of a frame instead
of ~60 small numpy calls per tip (which cost more than the arithmetic); the circles are fitted together
by :func:`vision.detect.fit_disks`.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from vision.detect import fit_disks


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


@njit(cache=True, nogil=True)
def _split_kernel(
    win8: np.ndarray, affine: np.ndarray, norms: np.ndarray, valid: np.ndarray, ok: np.ndarray
) -> np.ndarray:
    """Each window pixel's side of the two-colour split, (T, side, side) uint8 1 where ball: per window
    ``affine`` (T, 4, 4) float32 maps [x, 1] (x a pixel's colour) to (alpha_0, alpha_1, c_0, c_1),
    ``norms`` (T, 2) float32 the lines' squared lengths; the line of least cost c_k − norms_k alpha_k²
    gives the pixel's alpha, ball where it exceeds one half (and the pixel is ``valid``, its window
    ``ok``). In float32, as one matrix product over [x, 1] did it."""
    t_n, _, side, _ = win8.shape
    out = np.zeros((t_n, side, side), np.uint8)
    for t in range(t_n):
        if not ok[t]:
            continue
        m = affine[t]
        n0, n1 = norms[t, 0], norms[t, 1]
        for y in range(side):
            for x in range(side):
                if not valid[t, y, x]:
                    continue
                b = np.float32(win8[t, 0, y, x])
                g = np.float32(win8[t, 1, y, x])
                r = np.float32(win8[t, 2, y, x])
                a0 = m[0, 0] * b + m[0, 1] * g + m[0, 2] * r + m[0, 3]
                a1 = m[1, 0] * b + m[1, 1] * g + m[1, 2] * r + m[1, 3]
                c0 = m[2, 0] * b + m[2, 1] * g + m[2, 2] * r + m[2, 3] - n0 * (a0 * a0)
                c1 = m[3, 0] * b + m[3, 1] * g + m[3, 2] * r + m[3, 3] - n1 * (a1 * a1)
                s = a1 if c1 < c0 else a0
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


def _contours(local: np.ndarray, origin: np.ndarray, min_len: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Outer contours of every window's mask ``local`` (T, side, side) uint8 of at least ``min_len``
    points, in view pixels: points (N, 2) and the window each belongs to (N,).

    One cv2.findContours over the windows stacked with a blank row between them: a contour cannot
    cross the gap, and findContours treats the image edge as blank too, so each window's contours are
    the ones it has alone.
    """
    t_n, side, _ = local.shape
    stack = np.zeros((t_n, side + 1, side), np.uint8)
    stack[:, :side] = local
    cs, _ = cv2.findContours(stack.reshape(-1, side), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts, ids = [], []
    for c in cs:
        if len(c) < min_len:
            continue
        c = c.reshape(-1, 2)
        t = int(c[0, 1]) // (side + 1)
        pts.append(c - np.array([0, t * (side + 1)]) + origin[t])
        ids.append(np.full(len(c), t))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, int)
    order = np.argsort(np.concatenate(ids), kind="stable")
    return np.vstack(pts).astype(float)[order], np.concatenate(ids)[order]


_HEXAGON = np.stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)], axis=1)  # (6, 2)


def refine_tips(
    crops: list[np.ndarray],
    balls: list[np.ndarray],
    view_of: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    min_contrast: float = 12.0,
    retry_below: float = 0.3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel ball centres near the model's tips, all tips of a frame at once.

    ``crops`` (h, w, 3) uint8 and ``balls`` (h, w) uint8 (the model's ball mask at the same resolution)
    per view, flipped-view pixels; per tip ``view_of`` (T,) the index of its view, ``uv`` (T, 2) its
    coarse centre, ``radius`` (T,) the ball's radius in px. Returns centres (T, 2), contour support
    (T,) 0..1 and ``ok`` (T,) bool: False where the window has too little colour contrast between ball
    and surroundings (``min_contrast`` grey levels), lies mostly outside the view, or shows no contour.
    A fit with support under ``retry_below`` (0: never) is tried again from six seeds half a radius
    around the coarse centre, and the best supported of the seven kept: the centre may then lie up to
    about 0.6 radii from the coarse one (a half-hidden ball).
    """
    t_n = len(uv)
    uv = np.asarray(uv, float).reshape(t_n, 2)
    radius = np.broadcast_to(np.asarray(radius, float), (t_n,))
    view_of = np.asarray(view_of, int)
    if t_n == 0:
        return uv.copy(), np.zeros(0), np.ones(0, bool)
    reach = int(np.ceil(1.6 * radius.max())) + 2
    side = 2 * reach + 1
    origin = uv.astype(int) - reach  # window pixel (0, 0) in view pixels (x, y)
    win8, mask, valid = _windows(crops, balls, view_of, origin, side)
    span = valid.any(axis=1).sum(axis=1), valid.any(axis=2).sum(axis=1)  # columns, rows in the view
    ok = (span[0] >= 8) & (span[1] >= 8)
    steps = np.arange(side, dtype=float)
    dx = (origin[:, :1] + steps[None] - uv[:, :1]).astype(np.float32)  # (T, side)
    dy = (origin[:, 1:] + steps[None] - uv[:, 1:]).astype(np.float32)
    d2 = dy[:, :, None] ** 2 + dx[:, None, :] ** 2
    r2 = (radius * radius).astype(np.float32)[:, None, None]
    # the ball's colour where it meets its surroundings: a ball is shaded darker toward its outline, and
    # a split against its lit middle put the edge deeper into the ball where the surroundings are dark
    # (water) than where they are bright (the finger), pulling every centre toward its finger by
    # ~0.1 px; the ring from 0.75 to 0.92 radii (around the keypoint, inside the model's ball mask) is
    # the shade an edge pixel blends with (a ring from 0.6 radii still held some of the lit middle:
    # the tips' median error 0.060 mm against 0.054 now, `softhand eval-vision --detector learned`)
    inner = mask & valid & (d2 >= 0.5625 * r2) & (d2 < 0.8464 * r2)
    outer = ~mask & valid & (d2 > 1.5625 * r2) & (d2 < 2.56 * r2)
    n_in = inner.sum(axis=(1, 2))
    n_out = outer.sum(axis=(1, 2))
    ok &= (n_in >= 6) & (n_out >= 12)
    inner &= ok[:, None, None]
    outer &= ok[:, None, None]
    ti, yi, xi = np.nonzero(inner)
    mu_in = _segment_median(win8[ti, :, yi, xi].astype(float), ti, t_n)
    # the surroundings hold two colours as a rule (water and the finger's own body): a pixel on the ball's
    # edge is a blend of the ball and whichever of them it borders, so it is placed on that line
    outs = np.zeros((t_n, 2, 3))
    two = ok & (n_out >= 24)
    if two.any():  # clustered on every other pixel of the ring: the colours need no more
        sub = win8[two][:, :, ::2, ::2].reshape(int(two.sum()), 3, -1)
        seg, pos = np.nonzero(outer[two][:, ::2, ::2].reshape(len(sub), -1))
        counts = np.bincount(seg, minlength=len(sub))
        rank = np.arange(len(seg)) - (np.cumsum(counts) - counts)[seg]
        pts = np.zeros((len(sub), 3, max(1, int(counts.max()))), np.float32)
        weight = np.zeros((len(sub), pts.shape[2]), np.float32)
        pts[seg, :, rank] = sub[seg, :, pos]
        weight[seg, rank] = 1.0
        outs[two] = _two_means(pts, weight)
    axes = mu_in[:, None] - outs
    norms = np.einsum("tkc,tkc->tk", axes, axes)
    low = ok & (~two | (np.sqrt(norms.min(axis=1)) < min_contrast))
    if low.any():  # a thin ring, or a weak contrast with one of its colours: the ring's median colour
        to, yo, xo = np.nonzero(outer & low[:, None, None])
        outs[low] = _segment_median(win8[to, :, yo, xo].astype(float), to, t_n)[low, None]
    axes = mu_in[:, None] - outs
    norms = np.einsum("tkc,tkc->tk", axes, axes)
    ok &= np.sqrt(norms[:, 0]) >= min_contrast
    norms = np.where(norms > 0, norms, 1.0)
    # per pixel x and line k (surrounding colour k → ball colour): its place on the line, alpha_k, and
    # the squared distance off the line, |x − out_k|² − alpha_k² |axis_k|², of which |x|² is common to
    # both lines and drops out of the choice. Both are affine in x: one product with [x, 1] gives
    # alpha_k and c_k = |out_k|² − 2 out_k·x.
    affine = np.zeros((t_n, 4, 4))
    affine[:, :2, :3] = axes / norms[..., None]
    affine[:, :2, 3] = -np.einsum("tkc,tkc->tk", outs, axes) / norms
    affine[:, 2:, :3] = -2.0 * outs
    affine[:, 2:, 3] = np.einsum("tkc,tkc->tk", outs, outs)
    local = _split_kernel(win8, affine.astype(np.float32), norms.astype(np.float32), valid, ok)
    points, ids = _contours(local, origin)
    counts = np.bincount(ids, minlength=t_n)
    ok &= counts > 0
    per_tip = np.split(points, np.cumsum(counts)[:-1])
    centres, support = fit_disks(per_tip, radius - 0.5, uv)
    # the fit is local, and a ball its finger or a neighbour half hides has its visible part's middle
    # (where a keypoint lands) up to ~0.6 radii from its centre: where the fit from the keypoint finds
    # little of the circle, it is tried again on the same outline from six points half a radius
    # around the keypoint, and the best supported fit kept
    weak = np.flatnonzero(ok & (counts > 0) & ~(support >= retry_below))
    if len(weak) and retry_below > 0:
        ring = 0.5 * radius[weak, None, None] * _HEXAGON[None]  # (W, 6, 2)
        seeds = (uv[weak, None, :] + ring).reshape(-1, 2)
        owner = np.repeat(weak, len(_HEXAGON))
        c6, s6 = fit_disks([per_tip[t] for t in owner.tolist()], radius[owner] - 0.5, seeds)
        s6 = np.where(np.all(np.isfinite(c6), axis=1), s6, -1.0).reshape(len(weak), -1)
        best = np.argmax(s6, axis=1)
        better = s6[np.arange(len(weak)), best] > np.nan_to_num(support[weak], nan=-1.0)
        take = weak[better]
        centres[take] = c6.reshape(len(weak), -1, 2)[better, best[better]]
        support[take] = s6[better, best[better]]
    ok &= np.all(np.isfinite(centres), axis=1)
    return centres, support, ok
