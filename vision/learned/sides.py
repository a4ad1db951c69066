"""Full-resolution finger sides: the boundary model's mask edges snapped to the frame's own pixels.

The boundary model sees a view at about a third of its resolution and gives its logits at half that
(S/2: a cell is ~6.6 view pixels), so the sides of its mask, read from interpolated logits, are good to
a pixel or two. The thumbs suffer most: their tip directions and slopes are measured on those sides, and
their bending error's tail was twice the colour detector's. Near the edges of the model's mask (within
``band_px``: the band) each pixel is placed on the line from the surroundings' colour to the finger's,
the mean colours of the band's pixels just outside and just inside the model's mask, and is finger where
it lies past the half-way point. A finger's silhouette is drawn, and seen, as a blend of finger and
water along its edge, so the half-way point is where the edge is, at the view's full resolution.

Away from the model's edges its decision stands: a bubble, the bottle or a colour cast can move a side
by ``band_px`` at most, and where the two colours barely differ (``min_contrast``) the model's edges are
kept. Next to the palm (its class in the model's coarse output, or a cell around it) the mask may lose
pixels but not gain any: the palm's actuators are grey tubes that a two-colour split takes for finger
(the dark collar between a finger and its actuator is split correctly). Only the pixels near the coarse
cells the caller names are snapped (the detector names the thumbs': on the long fingers the model's
sides measured as well as snapped ones, ``softhand eval-vision --detector learned``), and the colours are
read from those pixels alone.

The pixel loop is compiled (numba, cached on disk beside this file; :func:`warm_up` compiles or loads it
once): a thumb's band holds a few thousand pixels, and numpy's gathers over them cost several times the
arithmetic.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _snap_kernel(
    mask: np.ndarray,
    band: np.ndarray,
    x0: int,
    y0: int,
    crop: np.ndarray,
    keep_out: np.ndarray,
    palm: np.ndarray,
    near: np.ndarray,
    cell_x: np.ndarray,
    cell_y: np.ndarray,
    start_x: np.ndarray,
    start_y: np.ndarray,
    min_contrast: float,
) -> int:
    """Snap ``mask`` (h, w) bool in place over ``band`` (bh, bw) uint8, whose pixel (0, 0) is the view's
    (x0, y0); ``crop`` (h, w, 3) uint8, ``keep_out`` (h, w) bool pixels out of the statistics, ``palm``
    and ``near`` (R, R) bool coarse cells (the model's palm; where to snap), ``cell_x`` (w,) and
    ``cell_y`` (h,) each pixel's coarse cell, ``start_x`` and ``start_y`` (R + 1,) each cell's first
    pixel (``band`` covers every cell of ``near``). Returns the number of pixels changed, −1 where there was
    nothing to snap or the colours lack contrast (the mask unchanged)."""
    r_y, r_x = palm.shape
    s_in = np.zeros(3)
    s_out = np.zeros(3)
    n_in = 0
    n_out = 0
    todo = np.empty((band.size, 2), np.int32)  # the band's pixels to snap, found in the first pass
    n = 0
    # the pixels of the cells to snap, cell by cell (a view's box of them is five times as many)
    for cy in range(r_y):
        for cx in range(r_x):
            if not near[cy, cx]:
                continue
            for y in range(start_y[cy], start_y[cy + 1]):
                for x in range(start_x[cx], start_x[cx + 1]):
                    if band[y - y0, x - x0] == 0:
                        continue
                    todo[n, 0] = y
                    todo[n, 1] = x
                    n += 1
                    if keep_out[y, x]:
                        continue
                    if mask[y, x]:
                        n_in += 1
                        for c in range(3):
                            s_in[c] += crop[y, x, c]
                    else:
                        n_out += 1
                        for c in range(3):
                            s_out[c] += crop[y, x, c]
    if n_in == 0 or n_out == 0:
        return -1
    axis = s_in / n_in - s_out / n_out
    n2 = axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]
    if n2 < min_contrast * min_contrast:
        return -1
    # alpha = (x − c_out)·axis / |axis|² = x·a + off: 0 at the surroundings' colour, 1 at the finger's
    a = axis / n2
    off = -(s_out[0] * a[0] + s_out[1] * a[1] + s_out[2] * a[2]) / n_out
    changed = 0
    for k in range(n):
        y, x = todo[k, 0], todo[k, 1]
        alpha = crop[y, x, 0] * a[0] + crop[y, x, 1] * a[1] + crop[y, x, 2] * a[2] + off
        new = alpha > 0.5
        old = mask[y, x]
        if new and not old:
            # no growth next to the palm: in its cells or the eight around each
            cy, cx = cell_y[y], cell_x[x]
            for j in range(max(0, cy - 1), min(r_y, cy + 2)):
                for i in range(max(0, cx - 1), min(r_x, cx + 2)):
                    if palm[j, i]:
                        new = False
        if new != old:
            mask[y, x] = new
            changed += 1
    return changed


def snap_sides(
    fingers: np.ndarray,
    crop: np.ndarray,
    palm: np.ndarray,
    near: np.ndarray,
    keep_out: np.ndarray,
    band_px: int = 3,
    min_contrast: float = 12.0,
) -> np.ndarray:
    """The finger mask (h, w) bool with its edges near the cells ``near`` snapped to the view's colours
    (see the module's notes).

    ``fingers`` (h, w) bool the model's finger mask at the view's resolution; ``crop`` (h, w, 3) uint8
    the view's pixels (the same flipped-view pixels; a flipped view of the frame is read as it is);
    ``palm`` and ``near`` (R, R) bool cells of the model's own resolution (a cell covers w/R × h/R
    pixels): the model's palm, and where to snap; ``keep_out`` (h, w) bool pixels left out of the colour
    statistics (the tip balls). Returns a new mask; the input is unchanged.
    """
    out = fingers.copy()
    hh, ww = fingers.shape
    r_y, r_x = near.shape
    cy, cx = np.nonzero(near)
    if len(cy) == 0:
        return out
    b = band_px
    # the box of the cells to snap, in view pixels, and the band within it: the pixels within band_px
    # of the mask's edge (its dilation minus its erosion)
    x0 = max(0, int(cx.min()) * ww // r_x - b)
    x1 = min(ww, -(-(int(cx.max()) + 1) * ww // r_x) + b)
    y0 = max(0, int(cy.min()) * hh // r_y - b)
    y1 = min(hh, -(-(int(cy.max()) + 1) * hh // r_y) + b)
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * b + 1, 2 * b + 1))
    band = cv2.morphologyEx(
        out.view(np.uint8)[y0:y1, x0:x1], cv2.MORPH_GRADIENT, k, borderType=cv2.BORDER_REPLICATE
    )
    cell_x = np.arange(ww) * r_x // ww
    cell_y = np.arange(hh) * r_y // hh
    start_x = -(-np.arange(r_x + 1) * ww // r_x)  # the first pixel x with x * r_x // ww == i
    start_y = -(-np.arange(r_y + 1) * hh // r_y)
    _snap_kernel(
        out, band, x0, y0, crop, keep_out, palm, near, cell_x, cell_y, start_x, start_y, float(min_contrast)
    )
    return out


def warm_up() -> None:
    """Compile (or load from the disk cache) the kernel now, on a tiny input, not on the first frame."""
    fingers = np.zeros((16, 16), bool)
    fingers[4:12, 6:10] = True
    crop = np.zeros((16, 16, 3), np.uint8)
    crop[fingers] = 200
    cells = np.zeros((4, 4), bool)
    snap_sides(fingers, crop[:, ::-1], cells, ~cells, np.zeros((16, 16), bool), 2)
