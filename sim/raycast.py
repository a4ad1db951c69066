"""Compiled loops of the simulated camera (numba, cached on disk): per-pixel depth testing and shading.

Every pixel of a view has a ray (a point and a unit direction in the hand frame, mm, from the view's camera
model with its lens distortion: :func:`sim.render.pixel_rays`). :func:`cast_view` tests each primitive of
the scene against the pixels of its bounding rectangle only, and keeps per pixel the nearest opaque surface
and the nearest partial one in front of it (by ray distance); :func:`shade_view` shades what was kept
(the surface point from the pixel's ray) and writes it into the composite frame, mirrored into the view's
region. Primitives (rows of ``params``, hand frame, mm):

* ``SPHERE``: centre x, y, z, radius (the fingertip balls),
* ``CAPSULE``: end a x, y, z, end b x, y, z, radius (a piece of a finger's or palm actuator's centreline),
* ``BOX``: x0, y0, z0, x1, y1, z1 (the palm body, axis-aligned),
* ``BAND``: centre x, y, radius, z0, z1 (a vertical cylinder's surface between two heights: the bottle's
  opaque label).

Balls and capsules are small against their distance from the camera, so each is tested through its outline
in the view (the ends projected by the view's model, lens distortion included, the radius in pixels at each
end): a pixel's distance ``d`` from the outline's axis gives its coverage ``clamp(½ + r − d, 0, 1)``
(anti-aliased edges; a partly covered pixel blends the nearer surface over the one behind) and the depth of
the front surface, the axis' ray distance less ``√(r² − d²)`` (mm). The box and the band are intersected
ray by ray; the bottle's translucent wall is one more layer (:func:`wall_hit`), blended over what lies
behind it. ``cache=True`` keeps the machine code beside this file; :func:`warm_up` compiles before a first
frame. Helpers read arrays by index and are inlined: an array view or a call per pixel cost more than the
pixel's arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SPHERE = 0
CAPSULE = 1
BOX = 2
BAND = 3

_INF = np.inf


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _box(ox, oy, oz, dx, dy, dz, p):
    """t of the hit of an axis-aligned box (slab method), inf if missed."""
    t0, t1 = -_INF, _INF
    for o, d, lo, hi in ((ox, dx, p[0], p[3]), (oy, dy, p[1], p[4]), (oz, dz, p[2], p[5])):
        if abs(d) < 1e-12:
            if o < lo or o > hi:
                return _INF
            continue
        a, b = (lo - o) / d, (hi - o) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
    return t0 if t0 <= t1 else _INF


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _cylinder(ox, oy, oz, dx, dy, dz, cx, cy, r, z0, z1):
    """The nearest t where the ray meets a vertical cylinder's surface between z0 and z1, inf if none."""
    qx, qy = ox - cx, oy - cy
    a = dx * dx + dy * dy
    if a < 1e-12:
        return _INF
    b = qx * dx + qy * dy
    c = qx * qx + qy * qy - r * r
    h = b * b - a * c
    if h < 0.0:
        return _INF
    sq = math.sqrt(h)
    for t in ((-b - sq) / a, (-b + sq) / a):
        z = oz + t * dz
        if z0 <= z <= z1:
            return t
    return _INF


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _keep(i, t, cover, k, tb, ib, te, ie, ae):
    """Offer pixel ``i`` a surface of primitive ``k`` at ray distance ``t`` covering ``cover`` of it."""
    if cover >= 1.0:
        if t < tb[i]:
            tb[i] = t
            ib[i] = k
    elif t < te[i]:
        te[i] = t
        ie[i] = k
        ae[i] = cover


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _disc_span(yc, cu, cv, r, lo, hi):
    """(lo, hi) widened by the row ``yc``'s chord of the disc of radius ``r`` px at (``cu``, ``cv``)."""
    dy = yc - cv
    if abs(dy) < r:
        half = math.sqrt(r * r - dy * dy)
        lo, hi = min(lo, cu - half), max(hi, cu + half)
    return lo, hi


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _edge_span(yc, u0, v0, u1, v1, lo, hi):
    """(lo, hi) widened by where the segment (u0, v0)–(u1, v1) crosses the row ``yc``."""
    if (v0 <= yc <= v1) or (v1 <= yc <= v0):
        dv = v1 - v0
        xc = u0 if abs(dv) < 1e-12 else u0 + (yc - v0) / dv * (u1 - u0)
        lo, hi = min(lo, xc), max(hi, xc)
        if abs(dv) < 1e-12:  # the edge lies along the row
            lo, hi = min(lo, u0, u1), max(hi, u0, u1)
    return lo, hi


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _row_span(yc, au, av, bu, bv, eu, ev, ee, rm):
    """The x interval (lo, hi) of row ``yc`` (px) within ``rm`` px of the segment a–b (``e`` = b − a,
    ``ee`` = |e|²): the row's chord of the stadium, the union of the two end discs and the band between
    them (a convex shape, so the chords' extremes bound it). lo > hi: the row misses it."""
    lo, hi = _disc_span(yc, au, av, rm, _INF, -_INF)
    lo, hi = _disc_span(yc, bu, bv, rm, lo, hi)
    if ee > 1e-12:
        n = math.sqrt(ee)
        nu, nv = -ev / n * rm, eu / n * rm  # the band's half-width across the segment
        p0u, p0v, p1u, p1v = au + nu, av + nv, bu + nu, bv + nv
        q0u, q0v, q1u, q1v = au - nu, av - nv, bu - nu, bv - nv
        lo, hi = _edge_span(yc, p0u, p0v, p1u, p1v, lo, hi)
        lo, hi = _edge_span(yc, q0u, q0v, q1u, q1v, lo, hi)
        lo, hi = _edge_span(yc, p0u, p0v, q0u, q0v, lo, hi)
        lo, hi = _edge_span(yc, p1u, p1v, q1u, q1v, lo, hi)
    return lo, hi


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _ahead_span(yc, au, av, gu, gv, lo, hi):
    """(lo, hi) narrowed to where row ``yc`` has gu (x − au) + gv (yc − av) ≥ 0 (px): the side of the
    start a chained piece tests (``g``: its axis through the map that makes it round). Widened by a
    pixel: the kernel's own test of each pixel decides, this only spares the pixels it would refuse."""
    if abs(gu) <= 1e-9 * abs(gv):  # the boundary along the row: the row is on one side of it
        if gv * (yc - av) < -1e-3 * abs(gv):
            return _INF, -_INF
        return lo, hi
    xb = au - gv * (yc - av) / gu
    if gu > 0.0:
        return max(lo, xb - 1.0), hi
    return lo, min(hi, xb + 1.0)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _byte(v):
    return 0 if v < 0.0 else (255 if v > 255.0 else int(v + 0.5))


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lit_round(x, y, flat, k, lit, mats, light):
    """The colour (B, G, R) floats of ball or capsule ``k`` at view pixel (``x``, ``y``), from the pixel's
    offset from its outline's axis (``flat`` row, :func:`_cast_round`): the normal in the primitive's own
    frame (across the line of sight along the view's columns and rows, and toward the camera), so no ray
    is needed; ``lit`` (P, 11): the light's and the half vector's directions in that frame
    (:func:`sim.scene.round_lighting`), then the outline's constants (:func:`round_table`); ``mats``
    (P, 4) albedo B, G, R and gloss; ``light`` (5,): the ambient and diffuse gains at 3, 4. Lambert with
    ambient light plus a Blinn highlight, as :func:`_shade`."""
    au, av = flat[k, 0], flat[k, 1]
    m00, m01, m11 = flat[k, 9], flat[k, 10], flat[k, 11]  # the map that makes the outline round
    eu, ev = lit[k, 9], lit[k, 10]  # the axis made round
    pu0, pv0 = x - au, y - av
    pu, pv = m00 * pu0 + m01 * pv0, m01 * pu0 + m11 * pv0
    sc = min(max((pu * eu + pv * ev) * lit[k, 6], 0.0), 1.0)
    inv_r = lit[k, 7] + sc * lit[k, 8]  # 1 / r, linear along the piece (its radius changes by < 1 %)
    nx, ny = (pu - sc * eu) * inv_r, (pv - sc * ev) * inv_r
    nz = math.sqrt(max(1.0 - nx * nx - ny * ny, 0.0))
    lam = max(0.0, nx * lit[k, 0] + ny * lit[k, 1] + nz * lit[k, 2])
    c = max(0.0, nx * lit[k, 3] + ny * lit[k, 4] + nz * lit[k, 5])
    c2 = c * c
    c8 = c2 * c2
    c8 = c8 * c8
    spec = mats[k, 3] * 255.0 * c8 * c8 * c8  # c²⁴: a tight highlight
    g = light[3] + light[4] * lam
    return mats[k, 0] * g + spec, mats[k, 1] * g + spec, mats[k, 2] * g + spec


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _round_row(k, y, xa, xb, g, w, tb, ib, te, ie, ae):
    """The pixels [xa, xb) of row ``y`` of :func:`_cast_round` (``g``: the piece's constants, see
    there). Returns the pixels it covers."""
    au, av, eu, ev, inv, m00, m01, m11, rmax2, ta, dt, ra, dr, ka, dk, r_mm, chained = g
    pv0 = y - av
    base = y * w
    n_own = 0
    for x in range(xa, xb):
        pu0 = x - au
        pu, pv = m00 * pu0 + m01 * pv0, m01 * pu0 + m11 * pv0
        s = (pu * eu + pv * ev) * inv
        if s < 0.0:
            if chained:
                continue
            s = 0.0
        elif s > 1.0:
            s = 1.0
        qu, qv = pu - s * eu, pv - s * ev
        d2 = qu * qu + qv * qv
        if d2 >= rmax2:
            continue
        i = base + x
        t_axis = ta + s * dt
        old_b = tb[i]
        near = t_axis - 1.02 * r_mm  # the nearest its surface can be on this ray (2 % for k's interpolation)
        r = ra + s * dr
        inner = r - 0.5
        if d2 <= inner * inner:
            cover = 1.0  # well inside: no square root for the rim
        else:
            cover = 0.5 + r - math.sqrt(d2)
            if cover <= 0.0:
                continue
        if near >= old_b:
            # something opaque is nearer than this piece can be: no depth to work out, nothing kept (a
            # partial surface behind the opaque one is never shown, whatever comes after), but the
            # pixel still counts as the piece's own if it covers half of it
            if cover >= 0.5:
                n_own += 1
            continue
        # the front surface's depth from the axis: √(r_mm² − d_mm²) = (r_mm / r) √(r² − d²)
        t = t_axis - (ka + s * dk) * math.sqrt(max(r * r - d2, 0.0))
        if cover >= 0.5:
            n_own += 1
        # _keep's test written out with the depth read above: through _keep (inlined) the whole
        # render took 33 ms a frame instead of 21 (`python -m benchmarks render`, pinhole)
        if cover >= 1.0:
            if t < old_b:
                tb[i] = t
                ib[i] = k
        elif t < te[i]:
            te[i] = t
            ie[i] = k
            ae[i] = cover
    return n_own


@njit(cache=True, nogil=True, error_model="numpy")
def _cast_round(k, rect, f, r_mm, w, tb, ib, te, ie, ae, span):
    """A ball or capsule by its outline in the view (``f``: ends (u, v), (u, v) px, their round radii px
    and ray distances mm, whether its start cap is drawn, the symmetric map m00, m01, m11 that makes the
    outline round and its largest stretch, :func:`sim.scene.outlines`): per pixel the distance to the
    outline's axis gives the coverage (anti-aliased to a pixel) and the depth of the front surface,
    ``t_axis − √(r² − d²)``. Widens each row's ``span`` (h, 2) (x0, x1) by the pixels it tested. Returns
    the pixels it covers (coverage ≥ ½)."""
    au, av, bu, bv, ra, rb, ta, tb_ = f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7]
    # the outline is round after the symmetric map m (an ellipse off the optical axis): offsets from a
    # are mapped before their distance to the axis is taken; the rows' chords are bounded in the image,
    # by the round radius times the map's largest stretch
    m00, m01, m11, stretch = f[9], f[10], f[11], f[12]
    iu, iv = bu - au, bv - av
    eu, ev = m00 * iu + m01 * iv, m01 * iu + m11 * iv
    ee = eu * eu + ev * ev
    rmax = max(ra, rb) + 0.5
    ka = r_mm / max(ra, 1e-9)  # mm per px across the outline at each end
    # a piece that continues a chain leaves its start to the previous piece's end cap: every pixel of a
    # finger is then tested by one or two pieces, not three
    start_cap = f[8] > 0.0
    g = (
        au, av, eu, ev, 1.0 / ee if ee > 1e-12 else 0.0, m00, m01, m11, rmax * rmax, ta, tb_ - ta, ra,
        rb - ra, ka, r_mm / max(rb, 1e-9) - ka, r_mm, not start_cap,
    )  # fmt: skip
    gu, gv = m00 * eu + m01 * ev, m01 * eu + m11 * ev  # s ≥ 0 where (p − a) · g ≥ 0
    n_own = 0
    iee = iu * iu + iv * iv
    for y in range(rect[1], rect[3]):
        # only the row's chord of the outline is tested, not the whole rectangle: a slanted piece's
        # rectangle is mostly empty; a chained piece's chord stops at its start (its start cap, the
        # previous piece's end cap, was two fifths of all the pixels tested)
        lo, hi = _row_span(float(y), au, av, bu, bv, iu, iv, iee, rmax * stretch)
        if not start_cap:
            lo, hi = _ahead_span(float(y), au, av, gu, gv, lo, hi)
        if lo > hi:
            continue
        xa = max(rect[0], math.floor(lo))
        xb = min(rect[2], math.ceil(hi) + 1)
        if xa >= xb:
            continue
        span[y, 0], span[y, 1] = min(span[y, 0], xa), max(span[y, 1], xb)
        n_own += _round_row(k, y, xa, xb, g, w, tb, ib, te, ie, ae)
    return n_own


@njit(cache=True, nogil=True, error_model="numpy")
def cast_view(ro, rd, w, kinds, params, rects, flat, pinhole, tb, ib, te, ie, ae, own, span):
    """Depth-test every primitive against the pixels of its rectangle; keep per pixel the nearest opaque
    surface and the nearest partial one in front of it.

    ``ro``, ``rd`` (h·w, 3) ray points and unit directions, row by row; ``kinds`` (P,) int, ``params``
    (P, 8) float, ``rects`` (P, 4) int (x0, y0, x1, y1), exclusive ends, clipped to the view); ``flat``
    (P, 13): a ball's or capsule's outline in the view (:func:`sim.scene.outlines`, :func:`_cast_round`),
    from the view's camera model at its ends (the balls and tubes are small against their distance:
    between the ends of a 7 mm piece the outline is straight to well under a pixel). A box or band is
    cast ray by ray. ``pinhole``: only hits with t > 0 count. Outputs per pixel (h·w,), clean before the
    call (inf / −1 / inf / −1): base t and primitive ``tb``, ``ib``, edge t, primitive and coverage ``te``, ``ie``, ``ae``;
    ``own`` (P,) counts each primitive's covered pixels as if nothing else were there; ``span`` (h, 2)
    (x0, x1) per row, clean before the call (w, 0), is widened to hold every pixel written.
    """
    for k in range(len(kinds)):
        kind = kinds[k]
        p = params[k]
        if kind <= CAPSULE:  # a ball or a capsule
            r_mm = p[3] if kind == SPHERE else p[6]
            own[k] = _cast_round(k, rects[k], flat[k], r_mm, w, tb, ib, te, ie, ae, span)
            continue
        n_own = 0
        for y in range(rects[k, 1], rects[k, 3]):
            if rects[k, 0] < rects[k, 2]:
                span[y, 0], span[y, 1] = min(span[y, 0], rects[k, 0]), max(span[y, 1], rects[k, 2])
            for x in range(rects[k, 0], rects[k, 2]):
                i = y * w + x
                ox, oy, oz = ro[i, 0], ro[i, 1], ro[i, 2]
                dx, dy, dz = rd[i, 0], rd[i, 1], rd[i, 2]
                if kind == BOX:
                    t = _box(ox, oy, oz, dx, dy, dz, p)
                else:
                    t = _cylinder(ox, oy, oz, dx, dy, dz, p[0], p[1], p[2], p[3], p[4])
                if t == _INF or (pinhole and t <= 0.0):
                    continue
                n_own += 1
                _keep(i, t, 1.0, k, tb, ib, te, ie, ae)
        own[k] = n_own


@njit(cache=True, nogil=True, error_model="numpy")
def wall_hit(ro, rd, rect, w, wall, pinhole, tw, span):
    """The bottle's translucent wall: per pixel of ``rect`` the t (h·w,) where the ray first meets its side
    or its lid (``wall``: centre x, y, radius, z0, z1), inf elsewhere (``tw`` set to inf before); each
    row's ``span`` (h, 2) widened to the rectangle."""
    cx, cy, r, z0, z1 = wall[0], wall[1], wall[2], wall[3], wall[4]
    for y in range(rect[1], rect[3]):
        if rect[0] < rect[2]:
            span[y, 0], span[y, 1] = min(span[y, 0], rect[0]), max(span[y, 1], rect[2])
        for x in range(rect[0], rect[2]):
            i = y * w + x
            ox, oy, oz = ro[i, 0], ro[i, 1], ro[i, 2]
            dx, dy, dz = rd[i, 0], rd[i, 1], rd[i, 2]
            t = _cylinder(ox, oy, oz, dx, dy, dz, cx, cy, r, z0, z1)
            if abs(dz) > 1e-12:  # the lid, a disc at z1
                tl = (z1 - oz) / dz
                px, py = ox + tl * dx - cx, oy + tl * dy - cy
                if px * px + py * py <= r * r and tl < t and (tl > 0.0 or not pinhole):
                    t = tl
            if pinhole and t <= 0.0:
                continue
            tw[i] = t


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _normal(kind, params, k, px, py, pz):
    """The outward unit normal of primitive ``k`` at (or, off its surface, nearest to) the point. Reads
    ``params`` by index: an array view per pixel costs reference counting."""
    if kind == SPHERE:
        nx, ny, nz = px - params[k, 0], py - params[k, 1], pz - params[k, 2]
    elif kind == CAPSULE:
        ax, ay, az = params[k, 0], params[k, 1], params[k, 2]
        bax, bay, baz = params[k, 3] - ax, params[k, 4] - ay, params[k, 5] - az
        baba = bax * bax + bay * bay + baz * baz
        s = ((px - ax) * bax + (py - ay) * bay + (pz - az) * baz) / max(baba, 1e-12)
        s = min(max(s, 0.0), 1.0)
        nx, ny, nz = px - ax - s * bax, py - ay - s * bay, pz - az - s * baz
    elif kind == BOX:
        # the face whose plane the point is nearest to
        ex = min(abs(px - params[k, 0]), abs(px - params[k, 3]))
        ey = min(abs(py - params[k, 1]), abs(py - params[k, 4]))
        ez = min(abs(pz - params[k, 2]), abs(pz - params[k, 5]))
        mid_x, mid_y, mid_z = (
            0.5 * (params[k, 0] + params[k, 3]),
            0.5 * (params[k, 1] + params[k, 4]),
            0.5 * (params[k, 2] + params[k, 5]),
        )
        nx = ny = nz = 0.0
        if ex <= ey and ex <= ez:
            nx = 1.0 if px > mid_x else -1.0
        elif ey <= ez:
            ny = 1.0 if py > mid_y else -1.0
        else:
            nz = 1.0 if pz > mid_z else -1.0
    else:
        nx, ny, nz = px - params[k, 0], py - params[k, 1], 0.0
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n < 1e-12:
        return 0.0, 0.0, 1.0
    return nx / n, ny / n, nz / n


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _shade(kinds, params, k, materials, mi, t, ox, oy, oz, dx, dy, dz, light):
    """Lambert with ambient light plus a Blinn highlight of primitive ``k`` (material row ``mi``) where the
    ray meets it at ``t``: (B, G, R) floats."""
    px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
    nx, ny, nz = _normal(kinds[k], params, k, px, py, pz)
    if nx * dx + ny * dy + nz * dz > 0.0:  # seen from inside (a band's far side): light its inside
        nx, ny, nz = -nx, -ny, -nz
    lx, ly, lz = light[0], light[1], light[2]
    lam = max(0.0, nx * lx + ny * ly + nz * lz)
    hx, hy, hz = lx - dx, ly - dy, lz - dz
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    spec = 0.0
    gloss = materials[mi, 3]
    if hn > 1e-12 and gloss > 0.0:
        c = max(0.0, (nx * hx + ny * hy + nz * hz) / hn)
        c2 = c * c
        c8 = c2 * c2
        c8 = c8 * c8
        spec = gloss * 255.0 * c8 * c8 * c8  # c²⁴: a tight highlight
    g = light[3] + light[4] * lam
    return materials[mi, 0] * g + spec, materials[mi, 1] * g + spec, materials[mi, 2] * g + spec


@njit(cache=True, nogil=True, error_model="numpy")
def shade_view(
    ro,
    rd,
    w,
    h,
    kinds,
    params,
    materials,
    labels,
    tb,
    ib,
    te,
    ie,
    ae,
    flat,
    lit,
    mats,
    tw,
    wall_rgba,
    wall_label,
    light,
    canvas,
    flip_x,
    flip_y,
    lab,
    write_lab,
    hist,
    span,
):
    """Shade what :func:`cast_view` kept and write it into ``canvas`` (h, w, 3) uint8 (the view's region of
    the composite frame, mirrored by ``flip_x``/``flip_y``), and, with ``write_lab``, the labels ``lab``
    (h, w) uint8 in flipped-view pixels (zero before); ``hist`` (256,) counts the pixels of each label
    value (all but 0; how much of each ball is seen, whether or not ``lab`` is written). ``materials`` (M, 4): albedo B, G, R and gloss, per primitive's row of ``labels``
    (P, 2) (label value, material index); ``wall_rgba`` (4,): the wall's tint B, G, R and opacity, ``wall_label`` its label;
    ``light`` (5,): unit direction to the light (hand frame), ambient and diffuse gains. Pixels that show
    nothing keep the canvas's background. Only the pixels of each row's ``span`` (h, 2) (x0, x1), which
    holds every pixel cast, are looked at, and their buffers are reset after (inf / −1, the span w, 0)
    for the next frame."""
    a_wall = wall_rgba[3]
    for y in range(h):
        x0, x1 = span[y, 0], span[y, 1]
        if x0 >= x1:
            continue
        span[y, 0], span[y, 1] = w, 0
        cy = h - 1 - y if flip_y else y
        for x in range(x0, x1):
            i = y * w + x
            k, e = ib[i], ie[i]
            tbi, tei, twi = tb[i], te[i], tw[i]
            if k < 0 and e < 0 and twi == _INF:
                continue  # nothing here: the buffers are clean already
            # the buffers cleared for the next frame as they are read (one pass, not two)
            tb[i], te[i], tw[i], ib[i], ie[i] = _INF, _INF, _INF, -1, -1
            has_edge = e >= 0 and tei < tbi
            front = tei if has_edge else tbi
            wall = twi < front
            if k < 0 and not has_edge and not wall:
                continue
            cx = w - 1 - x if flip_x else x
            ox = oy = oz = dx = dy = dz = 0.0
            if (k >= 0 and kinds[k] > CAPSULE) or (has_edge and kinds[e] > CAPSULE):
                ox, oy, oz = ro[i, 0], ro[i, 1], ro[i, 2]  # the ray, for the box's and band's shading
                dx, dy, dz = rd[i, 0], rd[i, 1], rd[i, 2]
            lv = 0
            if k >= 0:
                if kinds[k] <= CAPSULE:  # from its outline, without the pixel's ray
                    c0, c1, c2 = _lit_round(x, y, flat, k, lit, mats, light)
                else:
                    c0, c1, c2 = _shade(
                        kinds, params, k, materials, labels[k, 1], tbi, ox, oy, oz, dx, dy, dz, light
                    )
                lv = labels[k, 0]
            else:
                c0, c1, c2 = float(canvas[cy, cx, 0]), float(canvas[cy, cx, 1]), float(canvas[cy, cx, 2])
            if has_edge:
                if kinds[e] <= CAPSULE:
                    e0, e1, e2 = _lit_round(x, y, flat, e, lit, mats, light)
                else:
                    e0, e1, e2 = _shade(
                        kinds, params, e, materials, labels[e, 1], tei, ox, oy, oz, dx, dy, dz, light
                    )
                a = ae[i]
                c0, c1, c2 = a * e0 + (1.0 - a) * c0, a * e1 + (1.0 - a) * c1, a * e2 + (1.0 - a) * c2
                if a >= 0.5:
                    lv = labels[e, 0]
            if wall:
                c0 = a_wall * wall_rgba[0] + (1.0 - a_wall) * c0
                c1 = a_wall * wall_rgba[1] + (1.0 - a_wall) * c1
                c2 = a_wall * wall_rgba[2] + (1.0 - a_wall) * c2
                lv = wall_label
            hist[lv] += 1
            if write_lab:
                lab[y, x] = lv
            canvas[cy, cx, 0] = _byte(c0)
            canvas[cy, cx, 1] = _byte(c1)
            canvas[cy, cx, 2] = _byte(c2)


@njit(cache=True, nogil=True, error_model="numpy")
def bound_rects(uv, scale, hull_of, pad_mm, stretch, margin, w, h, rect):
    """Per primitive its bounding rectangle ``rect`` (P, 4) int (x0, y0, x1, y1; ends exclusive, clipped
    to the w × h view; all 0 when a point is not in view) from its slice [a, b) ``hull_of`` (P, 2) of
    the hull's pixels ``uv`` (Q, 2), widened by its ``pad_mm`` (P,) at the least ``scale`` (Q,) mm per
    pixel of the slice, times ``stretch``, plus ``margin`` px (:func:`sim.scene.view_rects`)."""
    for p in range(len(hull_of)):
        lo_u = lo_v = s = _INF
        hi_u = hi_v = -_INF
        bad = False
        for q in range(hull_of[p, 0], hull_of[p, 1]):
            u, v = uv[q, 0], uv[q, 1]
            bad = bad or not (math.isfinite(u) and math.isfinite(v))
            lo_u, hi_u = min(lo_u, u), max(hi_u, u)
            lo_v, hi_v = min(lo_v, v), max(hi_v, v)
            s = min(s, scale[q]) if not math.isnan(scale[q]) else scale[q]
        pad = pad_mm[p] / max(s, 1e-9) * stretch + margin
        if bad or not math.isfinite(pad):
            rect[p, 0] = rect[p, 1] = rect[p, 2] = rect[p, 3] = 0
            continue
        rect[p, 0] = min(max(math.floor(lo_u - pad), 0), w)
        rect[p, 1] = min(max(math.floor(lo_v - pad), 0), h)
        rect[p, 2] = min(max(math.ceil(hi_u + pad) + 1, 0), w)
        rect[p, 3] = min(max(math.ceil(hi_v + pad) + 1, 0), h)


@njit(cache=True, nogil=True, error_model="numpy")
def outline_rows(uv, ends, inverse, rows, chained, offset, shape, rho, dist, out):
    """The outline rows ``out`` (P, 13) of :func:`sim.scene.outlines` (zeroed before; a row that is not
    finite is left zero): for each ball or capsule ``rows`` (m,) its ends ``ends`` (2m,) (hull points:
    their pixels ``uv`` (Q, 2), ray distances ``dist`` (2m,) mm), their outlines (``offset`` (n, 2) px,
    ``shape`` (n, 2, 2), ``rho`` (n,) px of the distinct points, ``inverse`` (2m,): which is each end's),
    whether a chain continues through its start (``chained`` (P,)), the mean of its ends' maps and that
    mean's largest stretch (1 / its smallest eigenvalue, at most 2)."""
    m = len(rows)
    for j in range(m):
        p = rows[j]
        ia, ib = inverse[j], inverse[m + j]
        out[p, 0] = uv[ends[j], 0] + offset[ia, 0]
        out[p, 1] = uv[ends[j], 1] + offset[ia, 1]
        out[p, 2] = uv[ends[m + j], 0] + offset[ib, 0]
        out[p, 3] = uv[ends[m + j], 1] + offset[ib, 1]
        out[p, 4], out[p, 5] = rho[ia], rho[ib]
        out[p, 6], out[p, 7] = dist[j], dist[m + j]
        out[p, 8] = 0.0 if chained[p] else 1.0
        s00 = 0.5 * (shape[ia, 0, 0] + shape[ib, 0, 0])
        s01 = 0.5 * (shape[ia, 0, 1] + shape[ib, 0, 1])
        s11 = 0.5 * (shape[ia, 1, 1] + shape[ib, 1, 1])
        out[p, 9], out[p, 10], out[p, 11] = s00, s01, s11
        tr, det = s00 + s11, s00 * s11 - s01 * s01
        small = 0.5 * tr - math.sqrt(max(0.25 * tr * tr - det, 0.0))
        out[p, 12] = 1.0 / max(small, 0.5)
        for c in range(13):
            if not math.isfinite(out[p, c]):
                out[p, :] = 0.0
                break


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _dot3(a0, a1, a2, b0, b1, b2):
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(cache=True, nogil=True, error_model="numpy")
def pinhole_lighting(hull, hull_of, centre, u, lamp, out):
    """:func:`sim.scene.round_lighting` of a pinhole view, ``out`` (P, 6): per primitive the lamp's
    direction and the half vector's in its frame (x across the line of sight along ``u``, the view's
    columns; y = sight × x; z toward the camera), the line of sight from the camera ``centre`` (3,) mm
    to the middle of the primitive's first and last ``hull`` points (``hull_of`` (P, 2)); ``lamp`` (3,)
    unit, toward the lamp."""
    for p in range(len(hull_of)):
        a, b = hull_of[p, 0], max(hull_of[p, 1] - 1, hull_of[p, 0])
        d0 = 0.5 * (hull[a, 0] + hull[b, 0]) - centre[0]
        d1 = 0.5 * (hull[a, 1] + hull[b, 1]) - centre[1]
        d2 = 0.5 * (hull[a, 2] + hull[b, 2]) - centre[2]
        n = math.sqrt(_dot3(d0, d1, d2, d0, d1, d2))
        d0, d1, d2 = d0 / n, d1 / n, d2 / n
        du = _dot3(d0, d1, d2, u[0], u[1], u[2])
        x0, x1, x2 = u[0] - du * d0, u[1] - du * d1, u[2] - du * d2
        n = math.sqrt(_dot3(x0, x1, x2, x0, x1, x2))
        x0, x1, x2 = x0 / n, x1 / n, x2 / n
        y0, y1, y2 = d1 * x2 - d2 * x1, d2 * x0 - d0 * x2, d0 * x1 - d1 * x0
        h0, h1, h2 = lamp[0] - d0, lamp[1] - d1, lamp[2] - d2
        n = max(math.sqrt(_dot3(h0, h1, h2, h0, h1, h2)), 1e-12)
        h0, h1, h2 = h0 / n, h1 / n, h2 / n
        out[p, 0] = _dot3(x0, x1, x2, lamp[0], lamp[1], lamp[2])
        out[p, 1] = _dot3(y0, y1, y2, lamp[0], lamp[1], lamp[2])
        out[p, 2] = -_dot3(d0, d1, d2, lamp[0], lamp[1], lamp[2])
        out[p, 3] = _dot3(h0, h1, h2, x0, x1, x2)
        out[p, 4] = _dot3(h0, h1, h2, y0, y1, y2)
        out[p, 5] = -_dot3(h0, h1, h2, d0, d1, d2)


@njit(cache=True, nogil=True, error_model="numpy")
def round_table(flat, lit):
    """The outline constants :func:`_lit_round` would otherwise work out per pixel, into ``lit`` (P, 11)
    columns 6..10 from ``flat`` (P, 13) (:func:`sim.scene.outlines`): 1 / |m (b − a)|² of the outline's
    axis made round (0 for a ball), 1 / r at a and its change to b (px⁻¹), and the axis m (b − a) (px)."""
    for k in range(len(flat)):
        iu, iv = flat[k, 2] - flat[k, 0], flat[k, 3] - flat[k, 1]
        eu, ev = flat[k, 9] * iu + flat[k, 10] * iv, flat[k, 10] * iu + flat[k, 11] * iv
        ee = eu * eu + ev * ev
        lit[k, 6] = 1.0 / max(ee, 1e-12) if ee > 1e-12 else 0.0
        lit[k, 7] = 1.0 / max(flat[k, 4], 1e-6)
        lit[k, 8] = 1.0 / max(flat[k, 5], 1e-6) - lit[k, 7]
        lit[k, 9], lit[k, 10] = eu, ev


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now, on a tiny scene, instead of on the first frame."""
    w = h = 8
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    ro = np.stack([u.ravel() - 4.0, v.ravel() - 4.0, np.full(w * h, -50.0)], axis=1)
    rd = np.repeat(np.array([[0.0, 0.0, 1.0]]), w * h, axis=0)
    kinds = np.array([SPHERE, CAPSULE, BOX, BAND], np.int64)
    params = np.array(
        [
            [0.0, 0.0, 0.0, 2.0, 0, 0, 0, 0],
            [-3.0, 0.0, 1.0, 3.0, 0.0, 1.0, 1.0, 0],
            [-1.0, -1.0, 2.0, 1.0, 1.0, 3.0, 0, 0],
            [0.0, 0.0, 2.0, -5.0, 5.0, 0, 0, 0],
        ]
    )
    rects = np.array([[0, 0, w, h]] * 4, np.int64)
    tb, ib = np.full(w * h, np.inf, np.float32), np.full(w * h, -1, np.int32)
    te, ie, ae = np.full(w * h, np.inf, np.float32), np.full(w * h, -1, np.int32), np.zeros(w * h, np.float32)
    lit = np.tile([0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.1, 0.5, 0.0, 1.0, 0.0], (4, 1))
    mats = np.ones((4, 4)) * 100.0
    own = np.zeros(4, np.int64)
    flat = np.array(
        [
            [4.0, 4.0, 4.0, 4.0, 2.0, 2.0, 50.0, 50.0, 1.0, 1.0, 0.0, 1.0, 1.0],
            [1.0, 4.0, 7.0, 4.0, 1.0, 1.0, 51.0, 51.0, 0.0, 1.0, 0.0, 1.0, 1.0],
        ]
    )
    flat = np.vstack([flat, np.zeros((2, 13))])
    light = np.array([0.0, 0.0, -1.0, 0.5, 0.5])
    span = np.zeros((h, 2), np.int64)
    span[:, 0] = w
    for pinhole in (False, True):
        cast_view(ro, rd, w, kinds, params, rects, flat, pinhole, tb, ib, te, ie, ae, own, span)
        tw = np.full(w * h, np.inf, np.float32)
        wall_hit(ro, rd, rects[0], w, np.array([0.0, 0.0, 3.0, -5.0, 5.0]), pinhole, tw, span)
    canvas = np.zeros((h + 2, w + 2, 3), np.uint8)[1:-1, 1:-1]  # a region of a frame, as in use
    lab = np.zeros((h, w), np.uint8)
    materials = np.ones((2, 4)) * 100.0
    labels = np.array([[11, 0], [1, 1], [20, 1], [22, 1]], np.int64)
    light = np.array([0.0, 0.0, -1.0, 0.5, 0.5])
    shade_view(
        ro,
        rd,
        w,
        h,
        kinds,
        params,
        materials,
        labels,
        tb,
        ib,
        te,
        ie,
        ae,
        flat,
        lit,
        mats,
        tw,
        np.array([150.0, 140.0, 120.0, 0.35]),
        21,
        light,
        canvas,
        True,
        False,
        lab,
        True,
        np.zeros(256, np.int64),
        span,
    )
    _warm_up_tables()


def _warm_up_tables() -> None:
    """Compile (or load) the per-view table kernels: rectangles, outline rows, pinhole lighting."""
    uv = np.array([[1.0, 2.0], [3.0, np.nan]])
    hull_of = np.array([[0, 1], [0, 2]], np.int64)
    bound_rects(uv, np.ones(2), hull_of, np.ones(2), 1.12, 2.5, 8, 8, np.zeros((2, 4), np.int64))
    hull, axis = np.zeros((3, 3)), np.array([1.0, 0.0, 0.0])
    pinhole_lighting(
        hull, hull_of, np.array([0.0, 0.0, -50.0]), axis, np.array([0.0, 0.0, -1.0]), np.empty((2, 6))
    )
    round_table(np.zeros((2, 13)), np.zeros((2, 11)))
    two = np.array([0, 1], np.int64)
    shape = np.tile(np.eye(2), (2, 1, 1))
    none = np.zeros(2, np.bool_)
    outline_rows(
        uv, two, two, two[:1], none, np.zeros((2, 2)), shape, np.ones(2), np.ones(2), np.zeros((2, 13))
    )


__all__ = [
    "BAND",
    "BOX",
    "CAPSULE",
    "SPHERE",
    "bound_rects",
    "cast_view",
    "outline_rows",
    "pinhole_lighting",
    "round_table",
    "shade_view",
    "wall_hit",
    "warm_up",
]
