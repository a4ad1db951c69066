"""A ball's outline points placed on the image's edge half-way between its colour and the background's,
whatever the background: against dark water and a bright grey finger alike, through a JPEG's chroma."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vision.ball_edge import edge_points
from vision.detect import ColourThresholds

CENTRE = np.array([40.3, 39.6])
RADIUS = 11.0
BALL = np.array([0, 140, 255], float)  # BGR orange
WATER = np.array([70, 45, 25], float)
FINGER = np.array([195, 205, 205], float)


def _image(jpeg: int | None, seed: int = 0) -> np.ndarray:
    """An orange disk (80, 80, 3) BGR, water on the left half and a bright finger on the right, drawn at
    8x and averaged (anti-aliased), blurred 0.6 px, noisy, and as a JPEG of ``jpeg`` quality (4:2:0)."""
    s = 8
    yy, xx = np.mgrid[0 : 80 * s, 0 : 80 * s]
    x, y = (xx + 0.5) / s - 0.5, (yy + 0.5) / s - 0.5
    inside = np.hypot(x - CENTRE[0], y - CENTRE[1]) <= RADIUS
    bg = np.where((x < CENTRE[0])[..., None], WATER, FINGER)
    big = np.where(inside[..., None], BALL, bg)
    img = big.reshape(80, s, 80, s, 3).mean(axis=(1, 3))
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    img += np.random.default_rng(seed).normal(0, 2.5, img.shape)
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if jpeg is not None:
        img = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg])[1], cv2.IMREAD_COLOR)
    return img


def _mask_outline(img: np.ndarray) -> np.ndarray:
    """The ball mask's outline points (N, 2) px, as the colour detector thresholds it."""
    t = ColourThresholds()
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    hue = int(cv2.cvtColor(BALL.astype(np.uint8)[None, None], cv2.COLOR_BGR2HSV)[0, 0, 0])
    lo = np.array([max(0, hue - t.hue_tolerance), t.marker_s_min, t.marker_v_min], np.uint8)
    hi = np.array([hue + t.hue_tolerance, 255, 255], np.uint8)
    contours, _ = cv2.findContours(cv2.inRange(hsv, lo, hi), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return max(contours, key=len).reshape(-1, 2).astype(float)


def _radial_error(pts: np.ndarray) -> tuple[float, float]:
    """The median distance (px) of outline points (through the last pixels' centres, half a pixel
    inside the edge) from the true circle, on the water side and the finger side."""
    d = np.hypot(*(pts - CENTRE).T) + 0.5 - RADIUS
    side = pts[:, 0] < CENTRE[0] - 2
    far = pts[:, 0] > CENTRE[0] + 2
    return float(np.median(d[side])), float(np.median(d[far]))


@pytest.mark.parametrize("jpeg", [None, 85])
def test_outline_points_land_on_the_edge_against_either_background(jpeg):
    img = _image(jpeg)
    raw = _mask_outline(img)
    water_raw, finger_raw = _radial_error(raw)
    # the threshold meets the blurred edge off its middle, by as much as the mix of colours puts it
    assert max(abs(water_raw), abs(finger_raw)) > 0.3, (water_raw, finger_raw)
    moved = edge_points(img, raw, CENTRE + np.array([0.4, -0.3]))  # from a centre a little off, as predicted
    water, finger = _radial_error(moved)
    assert abs(water) < 0.15 and abs(finger) < 0.15, (water, finger, water_raw, finger_raw)


def test_points_without_contrast_or_outside_the_image_stay():
    img = np.full((40, 40, 3), 128, np.uint8)
    pts = np.array([[20.0, 10.0], [30.0, 20.0], [0.0, 20.0]])
    assert np.array_equal(edge_points(img, pts, np.array([20.0, 20.0])), pts)
