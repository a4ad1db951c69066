"""Compiled loops of the reconstruction's transmit stage: the refinement's projections and the candidates'
supporting detections (numba, cached on disk after the first compilation, as :mod:`vision.kernels`).

Both were a few numpy and OpenCV calls per view on arrays of a few rows, called dozens of times a frame:
the calls' overhead, not their arithmetic, was their cost. Here one call serves every view.

* :func:`project_rows_kernel`: OpenCV's ``projectPoints`` (pixels and the derivative by the camera-frame
  translation) written out in its own order of operations, so the results are OpenCV's to the bit (checked
  on 100 000 points of the simulated rig's views: the calibrations have no rational or thin-prism terms
  and no tilt, whose factors OpenCV multiplies by exact ones and zeros); orthographic views' linear
  projection beside it.
* :func:`nearest_kernel`: per candidate and pinhole view, the detection nearest the candidate's projection
  (:meth:`vision.transmit_rays.RayTransmitter._nearest`).

``cache=True`` keeps the machine code beside this file; :func:`warm_up` (``softhand warm-up``) compiles it
before the first frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from vision.kernels import arc_fit_kernel


@njit(cache=True, nogil=True, inline="always")
def _opencv_px(p, rot, trans, k, dist):
    """A hand point ``p`` (3,) mm through a pinhole view (``rot`` (3, 3), ``trans`` (3,), ``k`` (3, 3),
    ``dist`` (5,)) as ``cv2.projectPoints`` computes it: the pixel (u, v), the normalised coordinates
    (x, y), the reciprocal depth ``iz`` and the distortion's radial factor and r² (for the derivative)."""
    x = rot[0, 0] * p[0] + rot[0, 1] * p[1] + rot[0, 2] * p[2] + trans[0]
    y = rot[1, 0] * p[0] + rot[1, 1] * p[1] + rot[1, 2] * p[2] + trans[1]
    z = rot[2, 0] * p[0] + rot[2, 1] * p[1] + rot[2, 2] * p[2] + trans[2]
    iz = 1.0 / z if z != 0.0 else 1.0  # OpenCV multiplies by the reciprocal
    x *= iz
    y *= iz
    r2 = x * x + y * y
    r4 = r2 * r2
    cdist = 1 + dist[0] * r2 + dist[1] * r4 + dist[4] * (r4 * r2)
    a1 = 2 * x * y
    xd = x * cdist + dist[2] * a1 + dist[3] * (r2 + 2 * x * x)
    yd = y * cdist + dist[2] * (r2 + 2 * y * y) + dist[3] * a1
    return xd * k[0, 0] + k[0, 2], yd * k[1, 1] + k[1, 2], x, y, iz, cdist, r2, r4


@njit(cache=True, nogil=True)
def project_rows_kernel(points, row_point, row_view, pinhole, rots, trans, ks, dists, ortho, uv, d_cam):
    """Pixels of refinement rows: row ``r`` is point ``row_point[r]`` of ``points`` (n, 3) mm in view
    ``row_view[r]``. A pinhole view ``v`` (``pinhole[v]``) has ``rots[v]`` (3, 3), ``trans[v]`` (3,),
    ``ks[v]`` (3, 3), ``dists[v]`` (5,); an orthographic one ``ortho[v]`` (2, 4): per pixel axis the hand
    axis index, its sign, the origin px and the mm per px (its projection ``origin + s·P[i] / mm``).
    Writes ``uv`` (R, 2) px and ``d_cam`` (R, 2, 3): OpenCV's d(pixel)/d(translation) for a pinhole row
    (the caller turns it to d/dP, ``· R``, as before), untouched for an orthographic one."""
    for r in range(len(row_point)):
        p = points[row_point[r]]
        v = row_view[r]
        if not pinhole[v]:
            for c in range(2):
                i, s, origin, mm = int(ortho[v, c, 0]), ortho[v, c, 1], ortho[v, c, 2], ortho[v, c, 3]
                uv[r, c] = origin + (s * p[i]) / mm
            continue
        k, dist = ks[v], dists[v]
        u, w, x, y, iz, cdist, r2, r4 = _opencv_px(p, rots[v], trans[v], k, dist)
        uv[r, 0], uv[r, 1] = u, w
        for j in range(3):
            dxdt = iz if j == 0 else (0.0 if j == 1 else -x * iz)
            dydt = 0.0 if j == 0 else (iz if j == 1 else -y * iz)
            dr2dt = 2 * x * dxdt + 2 * y * dydt
            dcdist_dt = dist[0] * dr2dt + 2 * dist[1] * r2 * dr2dt + 3 * dist[4] * r4 * dr2dt
            da1dt = 2 * (x * dydt + y * dxdt)
            dmxdt = dxdt * cdist + x * dcdist_dt + dist[2] * da1dt + dist[3] * (dr2dt + 4 * x * dxdt)
            dmydt = dydt * cdist + y * dcdist_dt + dist[2] * (dr2dt + 4 * y * dydt) + dist[3] * da1dt
            d_cam[r, 0, j] = k[0, 0] * dmxdt
            d_cam[r, 1, j] = k[1, 1] * dmydt


@njit(cache=True, nogil=True)
def seed_rows_kernel(points, row_view, pinhole, rots, trans, ks, dists, ortho, uv, scale):
    """Each hand point ``points[r]`` (R, 3) mm in view ``row_view[r]`` (the views as
    :func:`project_rows_kernel` takes them): its pixel ``uv[r]`` (2,) as the view's ``project`` gives it
    (NaN at or behind a pinhole camera) and the view's ``mm_per_px_at`` there, ``scale[r]``."""
    for r in range(len(points)):
        p = points[r]
        v = row_view[r]
        if not pinhole[v]:
            for c in range(2):
                i, s, origin, mm = int(ortho[v, c, 0]), ortho[v, c, 1], ortho[v, c, 2], ortho[v, c, 3]
                uv[r, c] = origin + (s * p[i]) / mm
            scale[r] = ortho[v, 0, 3]
            continue
        rot, t, k = rots[v], trans[v], ks[v]
        z = rot[2, 0] * p[0] + rot[2, 1] * p[1] + rot[2, 2] * p[2] + t[2]
        u, w = _opencv_px(p, rot, t, k, dists[v])[:2]
        if not z > 0.0:
            u = w = math.nan
        uv[r, 0], uv[r, 1] = u, w
        scale[r] = z / (0.5 * (k[0, 0] + k[1, 1]))


@njit(cache=True, nogil=True)
def nearest_kernel(points, views, rots, trans, ks, dists, uv, seg, tol, chosen):
    """Per candidate of ``points`` (n, 3) mm and table view ``s``, the detection nearest its projection
    within ``tol`` mm at its local scale (:meth:`vision.transmit_rays.RayTransmitter._nearest`, step by
    step): ``views[s]`` indexes the pinhole view tables (``rots``, ``trans``, ``ks``, ``dists``, as
    :func:`project_rows_kernel`'s), or is −1 for a view left to the caller; the view's detections are
    ``uv[seg[s]:seg[s + 1]]`` px. Writes ``chosen`` (n, S): the index within the view, −1 for none (and
    a candidate at or behind the camera has none)."""
    for s in range(len(views)):
        v = views[s]
        if v < 0:
            continue
        rot, t, k = rots[v], trans[v], ks[v]
        focal = 0.5 * (k[0, 0] + k[1, 1])
        for j in range(len(points)):
            p = points[j]
            chosen[j, s] = -1
            z = rot[2, 0] * p[0] + rot[2, 1] * p[1] + rot[2, 2] * p[2] + t[2]
            if not z > 0.0:
                continue
            u, w = _opencv_px(p, rot, t, k, dists[v])[:2]
            scale = z / focal  # the view's mm per px at the candidate
            best, best_k = math.inf, -1
            for m in range(seg[s], seg[s + 1]):
                du, dw = u - uv[m, 0], w - uv[m, 1]
                mm = math.sqrt(du * du + dw * dw) * scale
                if mm < best:  # the first of equals, as argmin
                    best, best_k = mm, m - seg[s]
            if best < tol:
                chosen[j, s] = best_k


@njit(cache=True, nogil=True)
def inside_kernel(points, x0, y0, x1, y1):
    """The contour ``points`` (N, 2) int px strictly inside the box ``x0 < x < x1 − 1``,
    ``y0 < y < y1 − 1``, as floats (K, 2) in their order (:func:`vision.ball_refit._contour_points`: the
    stretches along the box's edge are where the box cut a blob; five array calls for a hundred points
    cost more than the contour's tracing)."""
    out = np.empty((len(points), 2))
    n = 0
    for i in range(len(points)):
        x, y = points[i, 0], points[i, 1]
        if x > x0 and x < x1 - 1 and y > y0 and y < y1 - 1:
            out[n, 0], out[n, 1] = x, y
            n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def _pair_count(seg, pairs):
    """How many pairs of detections the view pairs ``pairs`` (P, ≥2) make, view ``s`` holding
    ``seg[s]:seg[s + 1]``: the most candidates they can give."""
    total = 0
    for q in range(len(pairs)):
        a, b = pairs[q, 0], pairs[q, 1]
        total += (seg[a + 1] - seg[a]) * (seg[b + 1] - seg[b])
    return total


@njit(cache=True, nogil=True)
def pair_kernel(origins, dirs, seg, pairs, tol):
    """Midpoints (K, 3) mm of every pair of rays of two views that pass within ``tol`` mm
    (:meth:`vision.transmit_rays.RayTransmitter._pair_candidates`, whose numpy this is, operation by
    operation: its sums over three components run in order, as numpy's do): the rays ``origins``, ``dirs``
    (M, 3) stacked view by view (view ``s`` holds ``seg[s]:seg[s + 1]``), ``pairs`` (P, 2) the views paired,
    the midpoints in the order of the pairs, then of the first view's rays, then of the second's."""
    out = np.empty((_pair_count(seg, pairs), 3))
    n = 0
    for q in range(len(pairs)):
        a, b = pairs[q, 0], pairs[q, 1]
        for i in range(seg[a], seg[a + 1]):
            oa, da = origins[i], dirs[i]
            for j in range(seg[b], seg[b + 1]):
                ob, db = origins[j], dirs[j]
                w0, w1, w2 = oa[0] - ob[0], oa[1] - ob[1], oa[2] - ob[2]
                c = da[0] * db[0] + da[1] * db[1] + da[2] * db[2]  # cosine between the rays
                e = da[0] * w0 + da[1] * w1 + da[2] * w2
                f = db[0] * w0 + db[1] * w1 + db[2] * w2
                denom = max(1.0 - c * c, 1e-12)
                s = (c * f - e) / denom  # along a
                t = (f - c * e) / denom  # along b
                gap2 = 0.0
                for k in range(3):
                    g = (oa[k] + s * da[k]) - (ob[k] + t * db[k])
                    gap2 += g * g
                if math.sqrt(gap2) < tol:
                    for k in range(3):
                        out[n, k] = 0.5 * ((oa[k] + s * da[k]) + (ob[k] + t * db[k]))
                    n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def axis_pair_kernel(full, seg, pairs, tol):
    """Candidates (K, 3) mm of the orthographic transmitter (:meth:`vision.transmit.Transmitter.
    _pair_candidates`, whose numpy this is): ``full`` (M, 3) mm, every detection's hand coordinates (NaN
    on the axis its view does not see), view ``s`` holding ``seg[s]:seg[s + 1]``; for each pair
    (``pairs`` (P, 3): the two views and the axis they share) every two detections that agree within
    ``tol`` on it, their coordinates joined and the shared one averaged; in the order of the pairs, then
    of the first view's detections, then of the second's."""
    out = np.empty((_pair_count(seg, pairs), 3))
    n = 0
    for q in range(len(pairs)):
        a, b, shared = pairs[q, 0], pairs[q, 1], pairs[q, 2]
        for i in range(seg[a], seg[a + 1]):
            for j in range(seg[b], seg[b + 1]):
                if not abs(full[i, shared] - full[j, shared]) < tol:
                    continue
                for c in range(3):
                    out[n, c] = full[j, c] if math.isnan(full[i, c]) else full[i, c]
                out[n, shared] = 0.5 * (full[i, shared] + full[j, shared])
                n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def merge_kernel(points, tol):
    """Candidates (n, 3) mm with those within ``tol`` mm of a first one merged into their mean, in order of
    first appearance (:func:`vision.transmit._merge_duplicates`, whose numpy this is: distances as
    ``np.linalg.norm``'s, each mean as ``np.mean``'s, rows summed in order, then divided)."""
    n = len(points)
    used = np.zeros(n, np.bool_)
    out = np.empty((n, 3))
    m = 0
    for k in range(n):
        if used[k]:
            continue
        acc = np.zeros(3)
        count = 0
        for i in range(n):  # every unused candidate near k (k itself included), before any is marked
            if used[i] and i != k:
                continue
            d2 = 0.0
            for c in range(3):
                g = points[k, c] - points[i, c]
                d2 += g * g
            if math.sqrt(d2) < tol:
                for c in range(3):
                    acc[c] += points[i, c]
                count += 1
                used[i] = True
        for c in range(3):
            out[m, c] = acc[c] / count
        m += 1
    return out[:m]


#: open_water_kernel's one signature: a view's masks of any layout (whole arrays, or views of a larger one,
#: as the detectors leave them) convert to it, so one compiled version serves them all
_MASK = types.Array(types.bool_, 2, "A", readonly=True)
_OPEN_WATER_SIGNATURE = (_MASK, _MASK, types.intp[:, :], types.bool_[:], types.intp[:])


@njit([_OPEN_WATER_SIGNATURE], cache=True, nogil=True)
def open_water_kernel(body, marker, uv, skip, counts):
    """Adds 1 to ``counts[j]`` (n,) for each candidate whose pixel ``uv[j]`` (n, 2) int lies 2 px or more
    inside the view and whose 5 × 5 px about it hold neither ``body`` nor ``marker`` (h, w) bool, unless
    ``skip[j]`` (:meth:`vision.transmit.Transmitter._contradicted`, one view)."""
    h, w = body.shape
    for j in range(len(uv)):
        u, v = uv[j, 0], uv[j, 1]
        if skip[j] or not (2 <= u < w - 2 and 2 <= v < h - 2):
            continue
        seen = False
        for y in range(v - 2, v + 3):
            for x in range(u - 2, u + 3):
                if body[y, x] or marker[y, x]:
                    seen = True
        if not seen:
            counts[j] += 1


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):
    """``a[lo:lo + n].sum()``, n ≤ 128, as numpy adds it: in order under 8 values, else eight running sums
    combined in pairs and the remainder added in order."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = a[lo : lo + 8].copy()
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[lo + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a, lo, n):
    """``a[lo:lo + n].sum()`` as numpy adds it (its pairwise summation: :func:`_block_sum` up to 128
    values, above that the two halves, the first a multiple of 8, summed so and added), so a mean is
    numpy's to the bit. The halving runs on an explicit stack: numba's cached machine code of a function
    that calls itself crashed when loaded from the cache."""
    if n <= 128:
        return _block_sum(a, lo, n)
    seg_lo, seg_n = np.empty(64, np.int64), np.empty(64, np.int64)
    phase, left = np.zeros(64, np.int64), np.empty(64)
    top, val = 0, 0.0
    seg_lo[0], seg_n[0] = lo, n
    while top >= 0:
        m = seg_n[top]
        half = m // 2
        half -= half % 8
        if phase[top] == 0 and m <= 128:
            val = _block_sum(a, seg_lo[top], m)  # a leaf: its sum goes back to the segment that split
            top -= 1
        elif phase[top] == 0:  # first half
            phase[top] = 1
            top += 1
            seg_lo[top], seg_n[top], phase[top] = seg_lo[top - 1], half, 0
        elif phase[top] == 1:  # the first half's sum is in: the second half
            left[top], phase[top] = val, 2
            top += 1
            seg_lo[top], seg_n[top], phase[top] = seg_lo[top - 1] + half, m - half, 0
        else:
            val = left[top] + val
            top -= 1
    return val


@njit(cache=True, nogil=True)
def growth_kernel(points, bounds, centres, radius, whole, band):
    """Per fit ``j`` (S,) marked ``whole``: the mean of its outline points' distances from its centre less
    its ``radius`` over the points within ``band`` px of the circle, NaN for the others and where fewer
    than 8 points are (:func:`vision.ball_refit._outline_growth`, whose numpy this is: the distances as
    ``np.hypot``'s, the mean as ``np.mean``'s). The points of fit ``j`` are
    ``points[bounds[j]:bounds[j + 1]]`` (N, 2) px."""
    out = np.full(len(centres), np.nan)
    vals = np.empty(len(points))
    for j in range(len(centres)):
        if not whole[j]:
            continue
        n = 0
        for i in range(bounds[j], bounds[j + 1]):
            d = math.hypot(points[i, 0] - centres[j, 0], points[i, 1] - centres[j, 1])
            if abs(d - radius[j]) < band:
                vals[n] = d - radius[j]
                n += 1
        if n >= 8:
            out[j] = _pairwise_sum(vals, 0, n) / n
    return out


@njit(cache=True, nogil=True)
def arcs_kernel(points, bounds, which, centres, radius, band_in, band_out, iters, left):
    """:func:`vision.kernels.arc_fit_kernel` for each fit ``which[m]`` (K,), in place in ``centres``
    (S, 2) px: its points ``points[bounds[j]:bounds[j + 1]]`` (N, 2) px, its circle's ``radius[j]`` px;
    ``left[m]`` the steps left to numpy (:func:`vision.ball_refit._arc_fits`)."""
    for m in range(len(which)):
        j = which[m]
        cx, cy, n_left = arc_fit_kernel(
            points[bounds[j] : bounds[j + 1]],
            centres[j, 0],
            centres[j, 1],
            radius[j],
            band_in,
            band_out,
            iters,
        )
        centres[j, 0], centres[j, 1] = cx, cy
        left[m] = n_left


@njit(cache=True, nogil=True)
def owned_kernel(points, bounds, group, seeds, shapes, rho, which, owned_px, keep):
    """:func:`vision.ball_refit._owned` for every fit at once (its algorithm, its numpy's arithmetic): fit
    ``j`` (S,) has the round-frame outline points ``points[bounds[j]:bounds[j + 1]]`` (P, 2) px about its
    predicted outline centre ``seeds[j]`` (2,) px with the map ``shapes[j]`` (2, 2) and round radius
    ``rho[j]`` px; the fits of one mask share ``group[j]``. For each fit ``which[j]``, ``keep`` (P,) bool
    (all True before the call) is cleared at the points within ``owned_px`` of another fit's outline of the
    group (its centre taken into fit j's round frame) and nearer it than fit j's, unless fewer than 8
    points would be left."""
    for j in range(len(seeds)):
        if not which[j]:
            continue
        sx, sy = seeds[j, 0], seeds[j, 1]
        rj = rho[j] - 0.5
        cut = 0
        for i in range(bounds[j], bounds[j + 1]):
            px, py = points[i, 0], points[i, 1]
            best = np.inf
            for k in range(len(seeds)):
                if k == j or group[k] != group[j]:
                    continue
                dx, dy = seeds[k, 0] - sx, seeds[k, 1] - sy
                cx = sx + (dx * shapes[j, 0, 0] + dy * shapes[j, 1, 0])
                cy = sy + (dx * shapes[j, 0, 1] + dy * shapes[j, 1, 1])
                best = min(best, abs(math.hypot(px - cx, py - cy) - (rho[k] - 0.5)))
            if best < owned_px and best < abs(math.hypot(px - sx, py - sy) - rj):
                keep[i] = False
                cut += 1
        if bounds[j + 1] - bounds[j] - cut < 8:
            keep[bounds[j] : bounds[j + 1]] = True


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now, on a tiny input, instead of on the first frame."""
    eye = np.eye(3)[None]
    k = np.array([[[500.0, 0.0, 10.0], [0.0, 500.0, 10.0], [0.0, 0.0, 1.0]]])
    ortho = np.zeros((1, 2, 4))
    project_rows_kernel(
        np.array([[0.0, 0.0, 100.0]]), np.zeros(1, np.intp), np.zeros(1, np.intp), np.ones(1, np.bool_),
        eye, np.zeros((1, 3)), k, np.zeros((1, 5)), ortho, np.empty((1, 2)), np.empty((1, 2, 3)),
    )  # fmt: skip
    seed_rows_kernel(
        np.array([[0.0, 0.0, 100.0]]), np.zeros(1, np.intp), np.ones(1, np.bool_), eye, np.zeros((1, 3)), k,
        np.zeros((1, 5)), ortho, np.empty((1, 2)), np.empty(1),
    )  # fmt: skip
    chosen = np.empty((1, 1), np.intp)
    nearest_kernel(
        np.array([[0.0, 0.0, 100.0]]), np.zeros(1, np.intp), eye, np.zeros((1, 3)), k, np.zeros((1, 5)),
        np.array([[10.0, 10.0]]), np.array([0, 1], np.intp), 2.0, chosen,
    )  # fmt: skip
    inside_kernel(np.array([[1, 1], [2, 2]], np.int32), 0, 0, 4, 4)
    rays = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    pair_kernel(
        rays, np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]), np.array([0, 1, 2]), np.array([[0, 1]]), 2.5
    )
    merge_kernel(rays, 1.0)
    full = np.array([[1.0, 2.0, np.nan], [1.5, np.nan, 3.0]])
    axis_pair_kernel(full, np.array([0, 1, 2]), np.array([[0, 1, 0]]), 2.5)
    ring = np.stack([np.cos(np.arange(12.0)), np.sin(np.arange(12.0))], axis=1) * 5.0
    growth_kernel(ring, np.array([0, 12]), np.zeros((1, 2)), np.array([5.0]), np.ones(1, np.bool_), 1.5)
    arcs_kernel(
        ring,
        np.array([0, 12]),
        np.zeros(1, np.intp),
        np.zeros((1, 2)),
        np.array([5.0]),
        0.4,
        0.8,
        3,
        np.zeros(1, np.intp),
    )
    owned_kernel(
        ring, np.array([0, 12]), np.zeros(1, np.intp), np.zeros((1, 2)), np.eye(2)[None], np.array([5.0]),
        np.ones(1, np.bool_), 1.0, np.ones(12, np.bool_),
    )  # fmt: skip
    # a view's masks as the detector leaves them, whole arrays or views of a larger one: the one signature
    mask = np.zeros((8, 8), np.bool_)
    for a, b in ((mask, mask), (mask, mask[:, ::-1]), (mask[::-1], mask)):
        open_water_kernel(a, b, np.array([[4, 4]]), np.zeros(1, np.bool_), np.zeros(1, np.intp))


__all__ = [
    "arcs_kernel",
    "axis_pair_kernel",
    "growth_kernel",
    "inside_kernel",
    "merge_kernel",
    "nearest_kernel",
    "open_water_kernel",
    "owned_kernel",
    "pair_kernel",
    "project_rows_kernel",
    "seed_rows_kernel",
    "warm_up",
]
