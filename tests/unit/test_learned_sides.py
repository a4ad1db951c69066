"""The boundary model's finger sides snapped to the frame's pixels (vision.learned.sides)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vision.learned.sides import snap_sides

pytestmark = pytest.mark.timeout(30)

WATER = (118, 104, 52)
RIM = (121, 127, 127)
BODY = (165, 174, 174)
W, H = 120, 96
CELLS = 16  # the model's coarse grid: a cell is 7.5 × 6 px


def _finger(left: float, right: float, rim_bgr=BODY, body_bgr=BODY) -> np.ndarray:
    """A view (H, W, 3) uint8: water and a vertical finger from x = ``left`` to ``right`` (px, pixel
    centres at integers), with a rim of ``rim_bgr`` 3.5 px wide (the renderer's tubes have a dark one),
    drawn 16× finer and area-averaged (sub-pixel edges)."""
    s = 16
    big = np.zeros((H * s, W * s, 3), np.uint8)
    big[:] = WATER
    x0, x1 = round((left + 0.5) * s), round((right + 0.5) * s)
    big[:, x0:x1] = rim_bgr
    rim = round(3.5 * s)
    big[:, x0 + rim : x1 - rim] = body_bgr
    return cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)


def _mask(first: int, last: int) -> np.ndarray:
    """A finger mask (H, W) bool of columns first..last."""
    m = np.zeros((H, W), bool)
    m[:, first : last + 1] = True
    return m


def _cells(cols: slice | None = None) -> np.ndarray:
    c = np.zeros((CELLS, CELLS), bool)
    if cols is not None:
        c[:, cols] = True
    return c


NO_BALLS = np.zeros((H, W), bool)


def test_snap_sides_moves_the_model_edges_to_the_drawn_ones() -> None:
    # drawn from 40.3 to 70.6: pixels 41..70 are more than half finger
    img = _finger(40.3, 70.6)
    model = _mask(43, 69)  # the model's sides: 2 px in on the left, 1 px in on the right
    got = snap_sides(model, img, _cells(), ~_cells(), NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got, _mask(41, 70))
    assert not model[:, 41].any()  # the input is left as it was
    # a model that is too wide loses what it took from the water
    got = snap_sides(_mask(39, 72), img, _cells(), ~_cells(), NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got, _mask(41, 70))


def test_snap_sides_finds_a_shaded_finger_edge() -> None:
    # the renderer's tubes: a rim darker than the body, as far in colour from the body as from the water
    img = _finger(40.3, 70.6, rim_bgr=RIM)
    for model in (_mask(42, 69), _mask(40, 71)):  # a pixel in, a pixel out
        got = snap_sides(model, img, _cells(), ~_cells(), NO_BALLS, band_px=3)
        np.testing.assert_array_equal(got, _mask(41, 70))


def test_snap_sides_moves_no_edge_further_than_the_band() -> None:
    img = _finger(40.3, 70.6)
    model = _mask(47, 69)  # 6 px in on the left
    got = snap_sides(model, img, _cells(), ~_cells(), NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got[:, :44], False)
    np.testing.assert_array_equal(got, _mask(44, 70))


def test_snap_sides_never_grows_next_to_the_palm_but_may_shrink_there() -> None:
    img = _finger(40.3, 70.6)
    palm = _cells(slice(10, 16))  # the model's palm cells: x ≥ 75 px, the cells beside them from 67.5 px
    got = snap_sides(_mask(43, 68), img, palm, ~_cells(), NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got, _mask(41, 68))  # the right side may not grow toward the palm
    got = snap_sides(_mask(43, 72), img, palm, ~_cells(), NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got, _mask(41, 70))  # but gives up the water it took


def test_snap_sides_only_where_asked() -> None:
    img = _finger(40.3, 70.6)
    near = _cells(slice(0, 7))  # x < 52.5 px: the left side only
    got = snap_sides(_mask(43, 68), img, _cells(), near, NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got, _mask(41, 68))
    got = snap_sides(_mask(43, 68), img, _cells(), _cells(), NO_BALLS, band_px=3)
    np.testing.assert_array_equal(got, _mask(43, 68))


def test_snap_sides_keeps_the_model_edges_without_contrast() -> None:
    dim = (122, 106, 58)  # a finger barely brighter than the water
    img = _finger(40.3, 70.6, rim_bgr=dim, body_bgr=dim)
    model = _mask(43, 69)
    np.testing.assert_array_equal(snap_sides(model, img, _cells(), ~_cells(), NO_BALLS, band_px=3), model)
