"""Compiled inner loops of the per-frame pipeline (numba, cached on disk after the first compilation).

Several steps of the colour pipeline walk thousands of pixels, contour points or detections per frame
with a little arithmetic each; written with numpy they were a few dozen array calls per step, which was
most of the frame's budget, and here they are loops over the items themselves:

* the body pixels of the annulus around a tip and the finger's local axis from them
  (:func:`vision.boundary.local_axes`; the pixels' angles are one vectorised ``np.arctan2`` between the
  two, ten times cheaper than atan2 pixel by pixel),
* a thumb followed from its tip through circles of growing radius (:func:`vision.boundary.trace_finger`),
* the part of a body component within a path length of a seed (:func:`vision.boundary.thumb_component`),
* the robust fixed-radius circle fits of the tip balls (:func:`vision.detect.fit_disks`),
* a 3D candidate's supporting views (:meth:`vision.transmit.Transmitter._support`),
* the intersection of the views' planes into a 3D direction (:func:`vision.boundary.combine_directions_many`).

Each kernel is the algorithm of the function that calls it (documented there), step by step; the results
are the numpy versions' to rounding (checked on hundreds of frames when they were written). What OpenCV
does stays OpenCV's: ``cvtColor`` + ``inRange`` are vectorised, and a fused compiled loop doing the same
(bit-exact HSV) took 580 µs where they take 240 µs on a 100k-pixel view.

``cache=True`` keeps the machine code beside this file (``__pycache__``), so only the first process
after an install pays the compilation (a few seconds); :func:`warm_up` lets a long-running process pay it
before its first frame. ``nogil=True``: the online reconstruction runs beside the control loop's threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

_TWO_PI = 2.0 * math.pi
#: angular bins of the exit-direction histogram (:func:`local_axis_kernel`)
EXIT_BINS = 72
#: the narrowing windows' slack (rad) around the band's expected half-width, one pass each
SLACKS = (0.3, 0.12, 0.05)


@njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    """An angle (rad) into [−π, π)."""
    return (a + math.pi) % _TWO_PI - math.pi


@njit(cache=True, nogil=True)
def annulus_pixels(
    body: np.ndarray,
    u: float,
    v: float,
    start: float,
    stop: float,
    out_dx: np.ndarray,
    out_dy: np.ndarray,
    out_rho: np.ndarray,
    at: int,
) -> int:
    """The body pixels of a mask (h, w) bool whose centres lie ``start`` ≤ ρ < ``stop`` px from the tip
    (u, v): their offsets from the tip and ρ written to ``out_dx``, ``out_dy``, ``out_rho`` from index
    ``at`` on (room for (2⌈stop⌉ + 3)² is needed); returns how many. Row by row, each row only where it
    can cross the annulus."""
    h, w = body.shape
    rad = math.ceil(stop) + 1
    ui, vi = int(np.rint(u)), int(np.rint(v))
    fu, fv = u - ui, v - vi
    n = at
    for oy in range(-rad, rad + 1):
        y = vi + oy
        if y < 0 or y >= h:
            continue
        dy = oy - fv
        # only the row's stretches that can lie in the annulus (a pixel of margin; ρ is tested below)
        outer = math.sqrt(max(stop * stop - dy * dy, 0.0)) + 1.0
        inner = math.sqrt(start * start - dy * dy) - 1.0 if start * start > dy * dy else -1.0
        x_lo, x_hi = max(ui + math.floor(fu - outer), 0), min(ui + math.ceil(fu + outer), w - 1)
        hole_lo, hole_hi = ui + math.ceil(fu - inner), ui + math.floor(fu + inner)
        row = body[y]
        if hole_lo > hole_hi:  # a row that misses the hole: one stretch
            n = _row_pixels(row, x_lo, x_hi, ui, fu, dy, start, stop, out_dx, out_dy, out_rho, n)
            continue
        # the stretch left of the hole, then the one right of it (x rising: the order of one pass)
        n = _row_pixels(
            row, x_lo, min(x_hi, hole_lo - 1), ui, fu, dy, start, stop, out_dx, out_dy, out_rho, n
        )
        n = _row_pixels(
            row, max(x_lo, hole_hi + 1), x_hi, ui, fu, dy, start, stop, out_dx, out_dy, out_rho, n
        )
    return n - at


@njit(cache=True, nogil=True)
def _row_pixels(
    row: np.ndarray,
    x_lo: int,
    x_hi: int,
    ui: int,
    fu: float,
    dy: float,
    start: float,
    stop: float,
    out_dx: np.ndarray,
    out_dy: np.ndarray,
    out_rho: np.ndarray,
    n: int,
) -> int:
    """:func:`annulus_pixels` along one row (w,) bool from ``x_lo`` to ``x_hi``, the tip at column
    ``ui + fu``: each body pixel ``start`` ≤ ρ < ``stop`` px from it written at ``n`` on; returns the new
    ``n``."""
    for x in range(x_lo, x_hi + 1):
        if not row[x]:
            continue
        dx = x - ui - fu
        rho = math.sqrt(dx * dx + dy * dy)
        if start <= rho < stop:
            out_dx[n], out_dy[n], out_rho[n] = dx, dy, rho
            n += 1
    return n


@njit(cache=True, nogil=True)
def local_axis_kernel(
    angs: np.ndarray,
    rhos: np.ndarray,
    start: float,
    stop: float,
    radius: float,
    prior: float,
    band: float,
) -> tuple[bool, float, float, float, float]:
    """One finger's local axis from the body pixels of the annulus around its tip: their angles (N,)
    rad (image axes, from the tip) and chord lengths (N,) px (:func:`annulus_pixels`).

    ``prior`` is NaN when there is none. Returns (found, ψ₀ the chord angle extrapolated to the tip
    (rad, image axes, pointing into the body), the exit angle (rad), weight 0..1, reach (px)).
    The algorithm is :func:`vision.boundary.local_axis`'s, step by step.
    """
    n = len(angs)
    n_first = 0
    first_limit = start + 3.0 * band
    hist = np.zeros(EXIT_BINS, np.bool_)
    for k in range(n):
        if rhos[k] < first_limit:
            n_first += 1
            hist[int((angs[k] + math.pi) * (EXIT_BINS / _TWO_PI)) % EXIT_BINS] = True
    if n < 10 or n_first < 5:
        return False, 0.0, 0.0, 0.0, 0.0
    # -- where the body leaves the ball: the run of the first bands' histogram nearest the prior (within
    # 1.6 rad), or the widest without one; runs read round the circle from its first empty bin
    ff = -1
    for i in range(EXIT_BINS):
        if not hist[i]:
            ff = i
            break
    best_key = math.inf
    exit_angle = math.nan
    if ff < 0:  # every bin set: the one run (0, m)
        centre = -math.pi + EXIT_BINS * (math.pi / EXIT_BINS)
        key = -float(EXIT_BINS) if math.isnan(prior) else abs(_wrap(centre - prior))
        if math.isnan(prior) or key <= 1.6:
            exit_angle = centre
    else:
        i = 0
        while i < EXIT_BINS:
            if not hist[(ff + i) % EXIT_BINS]:
                i += 1
                continue
            a = i
            while i < EXIT_BINS and hist[(ff + i) % EXIT_BINS]:
                i += 1
            lo, hi = a + ff, i + ff
            centre = -math.pi + (lo + hi) * (math.pi / EXIT_BINS)
            if math.isnan(prior):
                key = -float(hi - lo)
            else:
                key = abs(_wrap(centre - prior))
                if key > 1.6:
                    continue
            if key < best_key:
                best_key = key
                exit_angle = centre
    if math.isnan(exit_angle):
        return False, 0.0, 0.0, 0.0, 0.0
    # -- narrowing windows around the band means: the angular middle of each band's crossing
    n_max = int((stop - start) / band)
    nb = n_max + 1
    centres = np.empty(nb)
    half = np.empty(nb)
    for j in range(nb):
        centres[j] = start + (j + 0.5) * band
        half[j] = math.asin(min(1.0, radius / centres[j]))
    expect = 2.0 * radius * band  # pixels of one finger crossing a band
    bands = np.empty(n, np.intp)
    rel = np.empty(n)
    for k in range(n):
        bands[k] = min(int((rhos[k] - start) / band), n_max)
        r = angs[k] - exit_angle
        rel[k] = r - _TWO_PI * np.rint(r / _TWO_PI)
    predicted = np.zeros(nb)
    cnt = np.zeros(nb)
    sums = np.zeros(nb)
    means = np.zeros(nb)
    a_fit, b_fit = 0.0, 0.0
    n_good = 0
    for slack in SLACKS:
        wrap = False
        for j in range(nb):
            if abs(predicted[j]) + half[j] + slack > math.pi:
                wrap = True  # a window reaching round past ±π (not seen on real fingers)
        cnt[:] = 0.0
        sums[:] = 0.0
        for k in range(n):
            j = bands[k]
            off = rel[k] - predicted[j]
            if wrap:
                off = _wrap(off)
            if abs(off) < half[j] + slack:
                cnt[j] += 1.0
                sums[j] += off
        n_good = nb
        for j in range(nb):
            means[j] = predicted[j] + sums[j] / max(cnt[j], 1.0)
            if n_good == nb and not (0.6 * expect < cnt[j] < 1.45 * expect):
                n_good = j  # the first band that is not one clean finger ends the fit
        if n_good < 3:
            return False, 0.0, 0.0, 0.0, 0.0
        # weighted line of the band means against ρ
        sw = sx = sy = 0.0
        for j in range(n_good):
            wt = math.sqrt(cnt[j])
            sw += wt
            sx += wt * centres[j]
            sy += wt * means[j]
        mx, my = sx / sw, sy / sw
        sxx = sxy = 0.0
        for j in range(n_good):
            wt = math.sqrt(cnt[j])
            dxj = centres[j] - mx
            sxx += wt * dxj * dxj
            sxy += wt * dxj * (means[j] - my)
        a_fit = sxy / sxx if sxx > 1e-12 else 0.0
        b_fit = my - a_fit * mx
        for j in range(nb):
            predicted[j] = a_fit * centres[j] + b_fit
    sq = 0.0
    for j in range(n_good):
        d = a_fit * centres[j] + b_fit - means[j]
        sq += d * d
    rms = math.sqrt(sq / max(n_good, 1))
    weight = min(1.0, n_good / 5.0) * math.exp(-rms / 0.03)
    return True, b_fit + exit_angle, exit_angle, weight, centres[max(n_good - 1, 0)]


@njit(cache=True, nogil=True)
def fit_disks_kernel(
    points: np.ndarray,
    starts: np.ndarray,
    stops: np.ndarray,
    radii: np.ndarray,
    seeds: np.ndarray,
    iters: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-radius robust circle fits: seed ``k`` of ``seeds`` (S, 2) to the contour points
    ``points[starts[k]:stops[k]]`` ((N, 2) float, px) with radius ``radii[k]`` (px). Returns the
    centres (S, 2) and the perimeter shares supported (S,). The algorithm is
    :func:`vision.detect.fit_disks`'s, step by step. The seeds of one blob share its contour's points
    (one copy of them, not one per seed)."""
    s = len(seeds)
    centres = seeds.copy()
    support = np.zeros(s)
    band = 4.5  # 3 × the 1.5 px Tukey scale
    longest = 0
    for k in range(s):
        longest = max(longest, stops[k] - starts[k])
    # scratch reused by every seed: which points are near its circle, the chosen ones' coordinates, and
    # the support's angular bins
    near = np.empty(longest, np.bool_)
    px = np.empty(longest)
    py = np.empty(longest)
    hit = np.zeros(64, np.bool_)
    for k in range(s):
        r = radii[k]
        cx, cy = centres[k, 0], centres[k, 1]
        p0, p1 = starts[k], stops[k]
        # the points near the seed's circle; the fit needs the shape, not every contour pixel: every
        # e-th of them, at most about 120
        near_tol = max(4.0, 0.6 * r)
        count = 0
        for i in range(p0, p1):
            dx, dy = points[i, 0] - cx, points[i, 1] - cy
            near[i - p0] = abs(math.sqrt(dx * dx + dy * dy) - r) < near_tol
            count += near[i - p0]
        if count < 5:  # too few points near its circle: the seed keeps its place and support 0
            continue
        every = 1 if count <= 120 else math.ceil(count / 120.0)
        m = 0
        rank = 0
        for i in range(p0, p1):
            if near[i - p0]:
                if rank % every == 0:
                    px[m], py[m] = points[i, 0], points[i, 1]
                    m += 1
                rank += 1
        cx, cy = _fit_disk_steps(px, py, m, cx, cy, r, band, iters)
        centres[k, 0], centres[k, 1] = cx, cy
        # perimeter share: angular coverage of the inliers in 64 bins
        hit[:] = False
        for q in range(m):
            dx, dy = px[q] - cx, py[q] - cy
            if abs(math.sqrt(dx * dx + dy * dy) - r) < 1.0:
                hit[int((math.atan2(dy, dx) + math.pi) * (64 / _TWO_PI)) % 64] = True
        support[k] = hit.sum() / 64.0
    return centres, support


@njit(cache=True, nogil=True)
def _fit_disk_steps(
    px: np.ndarray, py: np.ndarray, m: int, cx: float, cy: float, r: float, band: float, iters: int
) -> tuple[float, float]:
    """The Gauss–Newton steps of one fixed-radius fit (:func:`fit_disks_kernel`) over the points
    ``px[:m]``, ``py[:m]`` (px) from the centre (cx, cy), Tukey weights of scale ``band`` / 3; the
    centre (px) reached.

    Each step's per-point terms are one loop (no sum in it: the compiler runs it several points at a
    time), their sums a second one, in the points' order: the same sums, rounding and all."""
    terms = np.empty((6, m))
    for _ in range(iters):
        for q in range(m):
            dx, dy = px[q] - cx, py[q] - cy
            dist = max(math.sqrt(dx * dx + dy * dy), 1e-6)
            res = dist - r
            u2 = (res / band) ** 2
            wt = max(1.0 - u2, 0.0) ** 2
            jx, jy = dx / dist, dy / dist
            terms[0, q] = wt
            terms[1, q] = wt * jx * jx
            terms[2, q] = wt * jx * jy
            terms[3, q] = wt * jy * jy
            terms[4, q] = wt * jx * res
            terms[5, q] = wt * jy * res
        a00 = a01 = a11 = g0 = g1 = wsum = 0.0
        for q in range(m):
            wsum += terms[0, q]
            a00 += terms[1, q]
            a01 += terms[2, q]
            a11 += terms[3, q]
            g0 += terms[4, q]
            g1 += terms[5, q]
        if wsum < 5.0:
            break
        det = a00 * a11 - a01 * a01
        if abs(det) < 1e-9:
            break
        sx, sy = (a11 * g0 - a01 * g1) / det, (a00 * g1 - a01 * g0) / det
        cx += sx
        cy += sy
        if sx * sx + sy * sy < 1e-4:
            break
    return cx, cy


@njit(cache=True, nogil=True)
def trace_kernel(
    body: np.ndarray,
    u: float,
    v: float,
    radii: np.ndarray,
    bounds: np.ndarray,
    offset_x: np.ndarray,
    offset_y: np.ndarray,
    finger_radius: float,
    prior: float,
    max_turn: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A finger followed from its tip (u, v) through circles of ``radii`` (K,) px in a body mask (h, w)
    bool; ``prior`` NaN when there is none. Circle ``k``'s samples are ``offset_x``, ``offset_y``
    [``bounds[k]``:``bounds[k + 1]``] (px from the tip, at angles −π + j·2π/m, m samples). Returns the
    chord lengths (n,) px, the arc middles' angles (n,) rad (not unwrapped) and whether each arc was
    wider or narrower than one finger (n,) bool, for the circles before the first that shows no
    acceptable arc. The algorithm is :func:`vision.boundary.trace_finger`'s, step by step."""
    h, w = body.shape
    n_r = len(radii)
    out_rho = np.empty(n_r)
    out_ang = np.empty(n_r)
    out_merged = np.zeros(n_r, np.bool_)
    prev = prior
    limit = 1.6  # the first arc may leave the tip well away from the prior (a bent finger)
    n = 0
    for k in range(n_r):
        rho = radii[k]
        base = bounds[k]
        m = bounds[k + 1] - base
        step = _TWO_PI / m
        on = np.zeros(m, np.bool_)
        for j in range(m):
            x = int(np.rint(u + offset_x[base + j]))
            y = int(np.rint(v + offset_y[base + j]))
            if 0 <= x < w and 0 <= y < h:
                on[j] = body[y, x]
        # the circle's runs of body [a, b), in circular order from its first gap: a run through the
        # circle's start comes last, joined to the run that ends the circle (its end may exceed m)
        run_a = np.empty(m + 1, np.intp)
        run_b = np.empty(m + 1, np.intp)
        n_runs = 0
        j = 0
        while j < m:
            if not on[j]:
                j += 1
                continue
            a = j
            while j < m and on[j]:
                j += 1
            run_a[n_runs], run_b[n_runs] = a, j
            n_runs += 1
        if n_runs == 0:
            break
        first = 0
        if run_a[0] == 0 and run_b[0] != m:
            head_b = run_b[0]
            first = 1
            if n_runs > 1 and run_b[n_runs - 1] == m:
                run_b[n_runs - 1] = m + head_b
            else:
                run_a[n_runs], run_b[n_runs] = m, m + head_b
                n_runs += 1
        expect = 2.0 * math.asin(min(1.0, finger_radius / rho))
        best_key = math.inf
        best_centre, best_width = 0.0, 0.0
        for r in range(first, n_runs):
            a, b = run_a[r], run_b[r]
            width = (b - a) * _TWO_PI / m
            centre = (-math.pi + (a % m) * step) + 0.5 * width - math.pi / m
            if math.isnan(prev):
                key = abs(width - expect)
            else:
                turn = abs(_wrap(centre - prev))
                if turn > limit:
                    continue
                key = turn + 0.3 * abs(width - expect)
            if key < best_key:
                best_key, best_centre, best_width = key, centre, width
        if best_key == math.inf:
            break
        out_rho[n], out_ang[n] = rho, best_centre
        # wider: merged with another finger; narrower: partly hidden. Either biases the arc's middle.
        out_merged[n] = best_width > 1.4 * expect + 0.1 or best_width < 0.75 * expect
        n += 1
        prev = best_centre
        limit = max_turn
    return out_rho[:n], out_ang[:n], out_merged[:n]


@njit(cache=True, nogil=True)
def _combine(
    chosen: np.ndarray, seg_start: np.ndarray, axes: np.ndarray, values: np.ndarray, fallback: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray]:
    """The position (3,) mm of the detections ``chosen`` (S,) (index within each view's segment, −1 for
    none): per axis the median of the values measured on it (``fallback`` where none is), the largest
    spread (max − min) on any axis, and how many views measured each axis (3,)."""
    per_axis = np.empty((3, len(chosen)))
    seen = np.zeros(3, np.intp)
    for s in range(len(chosen)):
        if chosen[s] < 0:
            continue
        d = seg_start[s] + chosen[s]
        for c in range(2):
            i = axes[d, c]
            per_axis[i, seen[i]] = values[d, c]
            seen[i] += 1
    p = fallback.copy()
    spread = -math.inf
    for i in range(3):
        if seen[i]:
            p[i], lo, hi = _median_min_max(per_axis[i, : seen[i]])
            spread = max(spread, hi - lo)
    return p, spread, seen


@njit(cache=True, nogil=True)
def _median_min_max(vals: np.ndarray) -> tuple[float, float, float]:
    """The median (as ``np.median``: the mean of the two middle values of an even count), least and
    largest of ``vals`` (N,), N ≥ 1, by insertion sort of a copy: N is a view count (≤ 16), and numba's
    ``np.median`` with ``.min()``/``.max()`` cost 5 s of the first install's compilation."""
    n = len(vals)
    s = vals.copy()
    for i in range(1, n):
        v = s[i]
        j = i - 1
        while j >= 0 and s[j] > v:
            s[j + 1] = s[j]
            j -= 1
        s[j + 1] = v
    half = n >> 1
    med = s[half] if n & 1 else (s[half - 1] + s[half]) / 2
    return med, s[0], s[n - 1]


@njit(cache=True, nogil=True)
def support_kernel(
    p: np.ndarray,
    values: np.ndarray,
    axes: np.ndarray,
    seg_start: np.ndarray,
    seg_stop: np.ndarray,
    tol: float,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """The views that support a 3D candidate ``p`` (3,) mm and its position from them.

    The frame's detections are stacked view by view: detection ``d`` measures the hand axes
    ``axes[d]`` (2,) with ``values[d]`` (2,) mm, view ``s`` holds ``seg_start[s]:seg_stop[s]``. Twice: in
    each view the detection closest to ``p`` (largest difference on its axes) supports it if within
    ``tol`` mm, and ``p`` becomes their per-axis median. Then, while the views disagree by more than
    ``tol``/2 on an axis and more than two support it, the view farthest from ``p`` is dropped if that
    lowers the spread and leaves every axis measured (a ball partly hidden in one view pulls its centre).
    Returns (position (3,), chosen (S,) index within each view's segment or −1, spread mm (inf when no
    view supports it), axes seen (3,)); :meth:`vision.transmit.Transmitter._support` step by step."""
    n_s = len(seg_start)
    chosen = np.full(n_s, -1, np.intp)
    spread = math.inf
    seen = np.zeros(3, np.intp)
    for _ in range(2):
        chosen[:] = -1
        any_view = False
        for s in range(n_s):
            best, best_k = math.inf, -1
            for d in range(seg_start[s], seg_stop[s]):
                dev = max(abs(values[d, 0] - p[axes[d, 0]]), abs(values[d, 1] - p[axes[d, 1]]))
                if dev < best:
                    best, best_k = dev, d - seg_start[s]
            if best < tol:
                chosen[s] = best_k
                any_view = True
        if not any_view:
            return p, chosen, math.inf, np.zeros(3, np.intp)
        p, spread, seen = _combine(chosen, seg_start, axes, values, p)
    n_views = 0
    for s in range(n_s):
        if chosen[s] >= 0:
            n_views += 1
    while spread > 0.5 * tol and n_views > 2:
        worst, worst_dev = -1, -1.0
        for s in range(n_s):
            if chosen[s] < 0:
                continue
            d = seg_start[s] + chosen[s]
            dev = max(abs(values[d, 0] - p[axes[d, 0]]), abs(values[d, 1] - p[axes[d, 1]]))
            if dev > worst_dev:  # the first of equals, as max() over the views in order
                worst, worst_dev = s, dev
        rest = chosen.copy()
        rest[worst] = -1
        q, s2, seen2 = _combine(rest, seg_start, axes, values, p)
        if min(seen2[0], seen2[1], seen2[2]) == 0 or s2 >= spread:
            break
        chosen, p, spread, seen = rest, q, s2, seen2
        n_views -= 1
    return p, chosen, spread, seen


@njit(cache=True, nogil=True)
def _plane_direction(normals: np.ndarray, signs: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The unit direction (3,) closest to lying in every weighted view plane (normals (K, 3), weights
    (K,)): the smallest eigenvector of Σ w n nᵀ, signed to agree with the views' measured directions."""
    m = np.zeros((3, 3))
    for k in range(len(w)):
        for i in range(3):
            for j in range(3):
                m[i, j] += w[k] * normals[k, i] * normals[k, j]
    d = np.linalg.eigh(m)[1][:, 0].copy()
    agree = 0.0
    for k in range(len(w)):
        agree += w[k] * (signs[k, 0] * d[0] + signs[k, 1] * d[1] + signs[k, 2] * d[2])
    return -d if agree < 0 else d


@njit(cache=True, nogil=True)
def directions_kernel(
    d2: np.ndarray,
    u_vecs: np.ndarray,
    v_vecs: np.ndarray,
    looks: np.ndarray,
    base: np.ndarray,
    bounds: np.ndarray,
    max_err: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """3D directions from 2D ones: group ``g`` (a finger) has the views ``bounds[g]:bounds[g + 1]`` with
    their image direction ``d2`` (N, 2), axes ``u_vecs``, ``v_vecs`` and viewing direction ``looks``
    (N, 3) in the hand frame and weight ``base`` (N,). Returns each group's direction (G, 3), whether it
    has one (G,) bool and its conditioning (G,); :func:`vision.boundary.combine_directions_many`'s rounds
    step by step."""
    n_g = len(bounds) - 1
    out_d = np.zeros((n_g, 3))
    out_ok = np.zeros(n_g, np.bool_)
    out_cond = np.zeros(n_g)
    for g in range(n_g):
        a, b = bounds[g], bounds[g + 1]
        k_n = b - a
        signs = np.empty((k_n, 3))
        normals = np.empty((k_n, 3))
        for k in range(k_n):
            p, q = d2[a + k, 0], d2[a + k, 1]
            for i in range(3):
                signs[k, i] = p * u_vecs[a + k, i] + q * v_vecs[a + k, i]  # the direction in the hand frame
                normals[k, i] = -q * u_vecs[a + k, i] + p * v_vecs[a + k, i]  # the view plane's normal
        keep = np.ones(k_n, np.bool_)
        w = np.empty(k_n)
        shown = np.empty(k_n)
        done = False
        d = np.zeros(3)
        for _ in range(4):
            for k in range(k_n):
                w[k] = base[a + k] if keep[k] else 0.0
            for _ in range(2):
                d = _plane_direction(normals, signs, w)
                for k in range(k_n):
                    lk = looks[a + k, 0] * d[0] + looks[a + k, 1] * d[1] + looks[a + k, 2] * d[2]
                    shown[k] = 1.0 - lk * lk  # the direction's squared length in view k
                    w[k] = (base[a + k] if keep[k] else 0.0) * shown[k]
            if _count_above(w, 0.05) < 2:
                break
            # a view whose direction the others contradict (a trace that strayed) is dropped, once per round
            worst, worst_err = 0, -1.0
            for k in range(k_n):
                e = 0.0
                if keep[k] and shown[k] >= 0.05:
                    nd = normals[k, 0] * d[0] + normals[k, 1] * d[1] + normals[k, 2] * d[2]
                    e = abs(nd) / math.sqrt(max(shown[k], 1e-6))
                if e > worst_err:
                    worst, worst_err = k, e
            if worst_err < max_err:
                done = True
                break
            keep[worst] = False
        if not done:
            continue
        for k in range(k_n):
            lk = looks[a + k, 0] * d[0] + looks[a + k, 1] * d[1] + looks[a + k, 2] * d[2]
            w[k] = (base[a + k] if keep[k] else 0.0) * (1.0 - lk * lk)
        if _count_above(w, 0.05) < 2:
            continue
        m = np.zeros((3, 3))
        for k in range(k_n):
            for i in range(3):
                for j in range(3):
                    m[i, j] += w[k] * normals[k, i] * normals[k, j]
        vals = np.linalg.eigvalsh(m)
        # element by element: a slice assignment makes numba compile its shape-mismatch error path (string
        # formatting), 5 s of this kernel's 12 s compilation
        for i in range(3):
            out_d[g, i] = d[i]
        out_ok[g] = True
        out_cond[g] = (vals[1] - vals[0]) / max(vals[2], 1e-12)
    return out_d, out_ok, out_cond


@njit(cache=True, nogil=True)
def _count_above(values: np.ndarray, limit: float) -> int:
    """How many of ``values`` (N,) exceed ``limit``, without the temporary mask ``values > limit``."""
    n = 0
    for v in values:
        if v > limit:
            n += 1
    return n


@njit(cache=True, nogil=True)
def geodesic_kernel(mask, sx, sy, limit, out):
    """The pixels of ``mask`` (h, w) uint8 reachable from (``sx``, ``sy``) through set pixels by a path no
    longer than ``limit`` px, into ``out`` (h, w) uint8 (0 before the call); returns their count.

    Breadth-first in layers that alternate 4- and 8-connected steps (the octagonal distance): a layer
    reaches 1 px further along the axes and about 1.12 px along the diagonals, within about 11 % of the
    Euclidean path length in any direction, where 8-connected steps alone undercount diagonals by 29 %.
    """
    h, w = mask.shape
    if not (0 <= sx < w and 0 <= sy < h) or mask[sy, sx] == 0:
        return 0
    qx = np.empty(h * w, np.int64)
    qy = np.empty(h * w, np.int64)
    qx[0], qy[0] = sx, sy
    out[sy, sx] = 1
    head, tail, n = 0, 1, 1
    layer = 0
    while head < tail and layer < limit:
        diagonal = layer % 2 == 1
        end = tail
        while head < end:
            x, y = qx[head], qy[head]
            head += 1
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    if dx == 0 and dy == 0:
                        continue
                    if not diagonal and dx != 0 and dy != 0:
                        continue
                    xx, yy = x + dx, y + dy
                    if 0 <= xx < w and 0 <= yy < h and mask[yy, xx] != 0 and out[yy, xx] == 0:
                        out[yy, xx] = 1
                        qx[tail], qy[tail] = xx, yy
                        tail += 1
                        n += 1
        layer += 1
    return n


@njit(cache=True, nogil=True)
def area_batch_kernel(
    frame: np.ndarray,
    regions: np.ndarray,
    flips: np.ndarray,
    x_first: np.ndarray,
    x_weights: np.ndarray,
    y_first: np.ndarray,
    y_weights: np.ndarray,
    out: np.ndarray,
) -> None:
    """Area-averaged resize of frame regions into a model batch (:func:`vision.learned.preprocess.frame_batch`).

    ``frame`` (H, W, 3) uint8 BGR; per view ``regions`` (V, 4) x, y, w, h px and ``flips`` (V, 2) bool
    (mirror the columns, mirror the rows: the view's mirror undone on the small image). Output pixel i
    of view k along x averages source columns ``x_first[k, i] + j`` with weights ``x_weights[k, i, j]``
    (j < K, zero-padded; rows alike), OpenCV's INTER_AREA tables. ``out`` (V, 3, S, S) float32 gets RGB
    in 0..1, each value first rounded to a grey level as the uint8 resize training saw rounds it.
    Separable, rows first: a weighted sum of K whole source rows is one contiguous run of w·3 values
    (vectorised), which leaves S rows to sum across. The same sums as OpenCV's in another order: equal
    on every value of 10 hard-condition frames at S = 128; at S = 100, 22 values of 150 000 one grey
    level apart (a last-bit difference in a sum moves a rounding).
    """
    n_views, _, size, _ = out.shape
    k_n = x_weights.shape[2]
    scale = np.float32(1.0 / 255.0)
    for v in range(n_views):
        x0, y0, w = regions[v, 0], regions[v, 1], regions[v, 2]
        rows = np.zeros((size, (w + k_n) * 3), np.float32)  # zero-padded: a padded tap reads 0 · 0
        for i in range(size):
            acc = rows[i]
            for j in range(k_n):
                wt = y_weights[v, i, j]
                if wt != 0.0:
                    src = frame[y0 + y_first[v, i] + j, x0 : x0 + w].reshape(w * 3)
                    for m in range(w * 3):
                        acc[m] += wt * np.float32(src[m])
        for i in range(size):
            oi = size - 1 - i if flips[v, 1] else i
            for c in range(size):
                oc = size - 1 - c if flips[v, 0] else c
                a = x_first[v, c] * 3
                s0 = s1 = s2 = np.float32(0.0)
                for j in range(k_n):
                    wt = x_weights[v, c, j]
                    s0 += wt * rows[i, a + 3 * j]
                    s1 += wt * rows[i, a + 3 * j + 1]
                    s2 += wt * rows[i, a + 3 * j + 2]
                # BGR → RGB; rounded half to even as OpenCV's saturate_cast (lrint) rounds
                out[v, 0, oi, oc] = np.float32(min(max(np.rint(s2), 0.0), 255.0)) * scale
                out[v, 1, oi, oc] = np.float32(min(max(np.rint(s1), 0.0), 255.0)) * scale
                out[v, 2, oi, oc] = np.float32(min(max(np.rint(s0), 0.0), 255.0)) * scale


#: edge_kernel's one signature: a view image of any layout (a frame's region, flipped or not, or the whole
#: frame) and writable or not (a frame received from another process is read-only) converts to it, so one
#: compiled version serves them all (compiled per layout, the four took four times the warm-up's time)
_EDGE_SIGNATURE = (
    types.Array(types.uint8, 3, "A", readonly=True),
    types.float64[:, :],
    types.float64,
    types.float64,
    types.float64,
    types.float64,
    types.int64,
    types.int64,
    types.float64,
    types.float64,
)


@njit([_EDGE_SIGNATURE], cache=True, nogil=True)
def edge_kernel(
    image: np.ndarray,
    points: np.ndarray,
    cx: float,
    cy: float,
    t0: float,
    step: float,
    n_samples: int,
    n_avg: int,
    min_contrast: float,
    max_shift: float,
) -> np.ndarray:
    """Each outline point (N, 2) px moved along the ray from (``cx``, ``cy``) to where the colour of
    ``image`` (h, w, C) uint8, projected between the mean of the first ``n_avg`` and of the last
    ``n_avg`` of ``n_samples`` samples at ``t0 + k step`` px along the ray, crosses half-way (the
    crossing nearest ``t`` = 0.5), less 0.5 px; a point whose colours differ by less than
    ``min_contrast``, that has no such crossing within ``max_shift``, or whose samples leave the image,
    stays. :func:`vision.ball_edge.edge_points` step by step."""
    out = points.copy()
    h, w, nc = image.shape[0], image.shape[1], image.shape[2]
    prof = np.empty((n_samples, nc))
    inner, outer, d = np.empty(nc), np.empty(nc), np.empty(nc)
    f = np.empty(n_samples)
    for i in range(len(points)):
        px, py = points[i, 0], points[i, 1]
        rx, ry = px - cx, py - cy
        norm = math.sqrt(rx * rx + ry * ry)
        if norm <= 1.0:
            continue
        nx, ny = rx / norm, ry / norm
        ok = True
        for k in range(n_samples):
            t = t0 + k * step
            x, y = px + t * nx, py + t * ny
            # the bilinear sample written out here: as a call taking a row of ``prof`` it
            # cost a third of the kernel's time (a ball's hundred points, eleven samples each)
            if not (0.0 <= x <= w - 1.0 and 0.0 <= y <= h - 1.0):
                ok = False
                break
            x0, y0 = min(int(x), w - 2), min(int(y), h - 2)
            fx, fy = x - x0, y - y0
            for c in range(nc):
                a00, a10 = image[y0, x0, c], image[y0 + 1, x0, c]
                top = a00 + (float(image[y0, x0 + 1, c]) - a00) * fx
                bottom = a10 + (float(image[y0 + 1, x0 + 1, c]) - a10) * fx
                prof[k, c] = top + (bottom - top) * fy
        if not ok:
            continue
        dd = 0.0
        for c in range(nc):
            a, b = 0.0, 0.0
            for k in range(n_avg):
                a += prof[k, c]
                b += prof[n_samples - 1 - k, c]
            inner[c], outer[c] = a / n_avg, b / n_avg
            d[c] = outer[c] - inner[c]
            dd += d[c] * d[c]
        if dd < min_contrast * min_contrast:
            continue
        for k in range(n_samples):
            acc = 0.0
            for c in range(nc):
                acc += (prof[k, c] - inner[c]) * d[c]
            f[k] = acc / dd
        best = math.inf
        for k in range(n_samples - 1):
            if f[k] < 0.5 <= f[k + 1]:
                t = t0 + k * step + (0.5 - f[k]) / (f[k + 1] - f[k]) * step
                if abs(t - 0.5) < abs(best - 0.5):
                    best = t
        shift = best - 0.5
        if abs(shift) <= max_shift:
            out[i, 0] = px + shift * nx
            out[i, 1] = py + shift * ny
    return out


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _pinhole_px(x, y, z, k, dist):
    """One camera-frame point (mm) to pixels through ``k`` (3, 3; its focal lengths and principal point, no
    skew) and OpenCV's distortion (k1 k2 p1 p2 k3): ``cv2.projectPoints``'s model written out (NaN at or
    behind the camera)."""
    if z <= 0.0:
        return math.nan, math.nan
    a, b = x / z, y / z
    r2 = a * a + b * b
    radial = 1.0 + r2 * (dist[0] + r2 * (dist[1] + r2 * dist[4]))
    xd = a * radial + 2.0 * dist[2] * a * b + dist[3] * (r2 + 2.0 * a * a)
    yd = b * radial + dist[2] * (r2 + 2.0 * b * b) + 2.0 * dist[3] * a * b
    return k[0, 0] * xd + k[0, 2], k[1, 1] * yd + k[1, 2]


@njit(cache=True, nogil=True, error_model="numpy")
def outline_kernel(points, radius, rot, trans, k, dist, center, cos_a, sin_a, offset, shape, rho):
    """The pinhole outlines of balls (:func:`vision.outline.outline_shapes`, whose algorithm this is, step
    by step): ``points`` (N, 3) hand mm, ``radius`` (N,) mm, the view's ``rot`` (3, 3) and ``trans`` (3,)
    hand → camera, ``k`` (3, 3), ``dist`` (5,), camera ``center`` (3,) in the hand frame; ``cos_a``,
    ``sin_a`` (M,) the tangent circle's sample angles. Writes ``offset`` (N, 2) px, ``shape`` (N, 2, 2) and
    ``rho`` (N,) px (NaN and the identity where a ball has no outline)."""
    m = len(cos_a)
    for i in range(len(points)):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        lx, ly, lz = px - center[0], py - center[1], pz - center[2]
        d2 = lx * lx + ly * ly + lz * lz
        r = radius[i]
        kk = r * r / d2
        cx, cy, cz = center[0] + lx * (1.0 - kk), center[1] + ly * (1.0 - kk), center[2] + lz * (1.0 - kk)
        ring_r = r * math.sqrt(max(1.0 - kk, 0.0))
        dn = math.sqrt(d2)
        ax, ay, az = lx / dn, ly / dn, lz / dn
        # e1 = axis × helper, helper the x axis unless the axis is near it (then y)
        if abs(ax) < 0.9:
            e1x, e1y, e1z = 0.0, az, -ay
        else:
            e1x, e1y, e1z = -az, 0.0, ax
        n1 = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        e1x, e1y, e1z = e1x / n1, e1y / n1, e1z / n1
        e2x, e2y, e2z = ay * e1z - az * e1y, az * e1x - ax * e1z, ax * e1y - ay * e1x
        su = sv = suu = suv = svv = 0.0
        for j in range(m):
            qx = cx + ring_r * (cos_a[j] * e1x + sin_a[j] * e2x)
            qy = cy + ring_r * (cos_a[j] * e1y + sin_a[j] * e2y)
            qz = cz + ring_r * (cos_a[j] * e1z + sin_a[j] * e2z)
            u, v = _pinhole_px(
                rot[0, 0] * qx + rot[0, 1] * qy + rot[0, 2] * qz + trans[0],
                rot[1, 0] * qx + rot[1, 1] * qy + rot[1, 2] * qz + trans[1],
                rot[2, 0] * qx + rot[2, 1] * qy + rot[2, 2] * qz + trans[2],
                k,
                dist,
            )
            su += u
            sv += v
            suu += u * u
            suv += u * v
            svv += v * v
        mu, mv = su / m, sv / m
        # S = 2 · covariance of the projected ring (the outline's A Aᵀ), its map ρ S^(−½) written out
        sxx = 2.0 * (suu / m - mu * mu)
        sxy = 2.0 * (suv / m - mu * mv)
        syy = 2.0 * (svv / m - mv * mv)
        root = math.sqrt(max(sxx * syy - sxy * sxy, 1e-12))
        t = math.sqrt(sxx + syy + 2.0 * root)
        rr = math.sqrt(root)
        det = (sxx + root) * (syy + root) - sxy * sxy
        g = rr * t / det
        s00, s01, s11 = g * (syy + root), -g * sxy, g * (sxx + root)
        u0, v0 = _pinhole_px(
            rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0],
            rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1],
            rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2],
            k,
            dist,
        )
        offset[i, 0], offset[i, 1] = mu - u0, mv - v0
        if math.isfinite(rr) and math.isfinite(s00) and math.isfinite(s01) and math.isfinite(s11):
            shape[i, 0, 0], shape[i, 0, 1], shape[i, 1, 0], shape[i, 1, 1] = s00, s01, s01, s11
            rho[i] = rr
        else:
            shape[i, 0, 0], shape[i, 0, 1], shape[i, 1, 0], shape[i, 1, 1] = 1.0, 0.0, 0.0, 1.0
            rho[i] = math.nan


@njit(cache=True, nogil=True, error_model="numpy")
def arc_fit_kernel(points, cx, cy, radius, band_in, band_out, iters):
    """The Gauss–Newton steps of :func:`vision.ball_refit._arc_fit` (whose algorithm this is): a
    fixed-``radius`` circle's centre (``cx``, ``cy``) px refitted to the outline points (N, 2) from
    ``band_in`` px inside it to ``band_out`` px outside, ``iters`` steps at most. Returns the centre and
    the steps left when an arc too short to fix both directions stopped it (0: done; the caller takes
    those by least squares)."""
    for it in range(iters):
        n = 0
        a = b = e = f = g = 0.0
        for i in range(len(points)):
            dx, dy = points[i, 0] - cx, points[i, 1] - cy
            dist = math.hypot(dx, dy)
            res = dist - radius
            if -band_in < res < band_out:
                d = max(dist, 1e-9)
                ux, uy = dx / d, dy / d
                n += 1
                a += ux * ux
                b += ux * uy
                e += uy * uy
                f += ux * res
                g += uy * res
        if n < 8:
            return cx, cy, 0
        det = a * e - b * b
        if det <= 1e-9 * (a + e) ** 2:
            return cx, cy, iters - it
        sx, sy = (e * f - b * g) / det, (a * g - b * f) / det
        cx += sx
        cy += sy
        if math.hypot(sx, sy) < 1e-3:
            break
    return cx, cy, 0


@njit(cache=True, nogil=True)
def apart_kernel(x: np.ndarray, y: np.ndarray, min_dist: float, max_n: int) -> np.ndarray:
    """Greedy thinning of points (x, y) (N,) px taken in order: the indices (K,) of those farther than
    ``min_dist`` px from every one kept before them, at most ``max_n`` (the seeds of
    :func:`vision.detect._dt_seeds` and :func:`vision.detect._several_balls`). ``math.hypot`` is the
    C library's ``hypot``, as ``np.hypot`` is."""
    kept = np.empty(len(x), np.intp)
    n = 0
    for i in range(len(x)):
        ok = True
        for j in range(n):
            k = kept[j]
            if not math.hypot(x[i] - x[k], y[i] - y[k]) > min_dist:
                ok = False
                break
        if ok:
            kept[n] = i
            n += 1
            if n >= max_n:
                break
    return kept[:n]


@njit(cache=True, nogil=True)
def finish_kernel(
    centres: np.ndarray,
    supports: np.ndarray,
    bounds: np.ndarray,
    merged: np.ndarray,
    radius: float,
    min_support: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Which fits of each blob are kept (:func:`vision.detect.finish_disks`, step by step): blob ``b``'s
    fits are ``centres`` (S, 2) px and ``supports`` (S,) [``bounds[b]``:``bounds[b + 1]``], ``merged``
    (B,) whether it holds several balls. Fits under the support limit are dropped; one within half a
    ``radius`` of a kept one replaces it when better supported, else is dropped; a one-ball blob keeps
    its best (the first of the best). Returns the kept fits' indices (K,), blob by blob in their order,
    and how many per blob (B,)."""
    idx = np.empty(len(supports), np.intp)
    counts = np.zeros(len(bounds) - 1, np.intp)
    out = 0
    for b in range(len(bounds) - 1):
        start = out
        limit = min_support + 0.1 if merged[b] else min_support
        for i in range(bounds[b], bounds[b + 1]):
            if supports[i] < limit:
                continue
            dup = -1
            for j in range(start, out):
                f = idx[j]
                if math.hypot(centres[i, 0] - centres[f, 0], centres[i, 1] - centres[f, 1]) < 0.5 * radius:
                    dup = j
                    break
            if dup >= 0:
                if supports[i] > supports[idx[dup]]:
                    idx[dup] = i
                continue
            idx[out] = i
            out += 1
        if not merged[b] and out > start:
            best = start
            for j in range(start + 1, out):
                if supports[idx[j]] > supports[idx[best]]:
                    best = j
            idx[start] = idx[best]
            out = start + 1
        counts[b] = out - start
    return idx[:out], counts


@njit(cache=True, nogil=True)
def spread_kernel(contour: np.ndarray, cx: float, cy: float) -> float:
    """How much the distances (px) of a contour's points (N, 1, 2) int32 from (cx, cy) px vary: the
    largest less the smallest (``math.hypot`` is the C library's ``hypot``, as ``np.hypot`` is)."""
    lo, hi = math.inf, -math.inf
    for i in range(contour.shape[0]):
        d = math.hypot(contour[i, 0, 0] - cx, contour[i, 0, 1] - cy)
        lo = min(lo, d)
        hi = max(hi, d)
    return hi - lo


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now, on a tiny input, instead of on the first frame."""
    body = np.zeros((64, 64), np.bool_)
    body[30:34, 32:] = True
    out = np.empty(2000), np.empty(2000), np.empty(2000)
    n = annulus_pixels(body, 32.0, 32.0, 4.0, 20.0, *out, 0)
    local_axis_kernel(np.arctan2(out[1][:n], out[0][:n]), out[2][:n], 4.0, 20.0, 2.0, math.nan, 2.0)
    radii, bounds = np.array([4.0]), np.array([0, 48])
    phi = np.linspace(-math.pi, math.pi, 48, endpoint=False)
    trace_kernel(body, 32.0, 32.0, radii, bounds, 4.0 * np.cos(phi), 4.0 * np.sin(phi), 2.0, math.nan, 0.6)
    t = np.linspace(0.0, _TWO_PI, 40, endpoint=False)
    pts = np.stack([10.0 + 5.0 * np.cos(t), 10.0 + 5.0 * np.sin(t)], axis=1)
    fit_disks_kernel(pts, np.array([0]), np.array([40]), np.array([5.0]), np.array([[10.5, 9.5]]), 5)
    # columns of a seed array (strided) and separate coordinate arrays: both layouts are called
    apart_kernel(pts[:, 0], pts[:, 1], 2.0, 6)
    apart_kernel(pts[:, 0].copy(), pts[:, 1].copy(), 2.0, 6)
    spread_kernel(np.zeros((4, 1, 2), np.int32), 1.0, 1.0)
    finish_kernel(pts, np.linspace(0.0, 1.0, 40), np.array([0, 20, 40]), np.array([False, True]), 5.0, 0.25)
    axes = np.array([[0, 1], [0, 2], [1, 2]], np.intp)
    values = np.array([[1.0, 2.0], [1.1, 3.0], [2.1, 2.9]])
    starts, stops = np.array([0, 1, 2], np.intp), np.array([1, 2, 3], np.intp)
    support_kernel(np.array([1.0, 2.0, 3.0]), values, axes, starts, stops, 2.0)
    eye = np.eye(3)
    d2 = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    directions_kernel(d2, eye[[0, 0, 1]], eye[[1, 2, 2]], eye[[2, 1, 0]], np.ones(3), np.array([0, 3]), 0.07)
    geodesic_kernel(body.astype(np.uint8), 40, 32, 10.0, np.zeros((64, 64), np.uint8))
    # the detector's view images: a frame's region (flipped or not; the whole frame where one view fills
    # it), of a decoded frame or read-only (a frame received from another process, np.frombuffer): each
    # must take edge_kernel's one compiled signature (a TypeError here, not a compile in a trial)
    frame = np.zeros((16, 16, 3), np.uint8)
    fixed = frame.copy()
    fixed.setflags(write=False)
    for image in (frame, frame[2:14, ::-1], fixed, fixed[2:14, ::-1]):
        edge_kernel(image, np.array([[6.0, 3.0]]), 6.0, 6.0, -2.0, 0.5, 11, 2, 40.0, 1.5)
    arc_fit_kernel(pts, 10.2, 9.9, 5.0, 0.4, 0.8, 3)
    ring = np.linspace(0.0, _TWO_PI, 4, endpoint=False)
    outline_kernel(
        np.array([[0.0, 0.0, 100.0]]), np.array([8.0]), np.eye(3), np.zeros(3), np.eye(3) * 500.0,
        np.zeros(5), np.zeros(3), np.cos(ring), np.sin(ring), np.empty((1, 2)), np.empty((1, 2, 2)),
        np.empty(1),
    )  # fmt: skip
    first, weights = np.array([[0, 2]], np.intp), np.full((1, 2, 2), 0.5, np.float32)
    area_batch_kernel(
        np.zeros((4, 4, 3), np.uint8),
        np.array([[0, 0, 4, 4]], np.intp),
        np.zeros((1, 2), np.bool_),
        first,
        weights,
        first,
        weights,
        np.empty((1, 3, 2, 2), np.float32),
    )
