"""The learned detector's batched full-resolution refinement (vision.learned.refine)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vision.learned.refine import refine_tips

pytestmark = pytest.mark.timeout(30)


def _ball_scene(centre: tuple[float, float], radius: float, ball_bgr, water_bgr, body_bgr, size=(160, 140)):
    """A view (h, w, 3) uint8: water, a finger body band, and an anti-aliased ball; its true mask."""
    w, h = size
    scale = 16  # supersampled, then area-averaged: sub-pixel edges as a camera sees them
    big = np.zeros((h * scale, w * scale, 3), np.uint8)
    big[:] = water_bgr
    cx, cy = centre
    cv2.rectangle(
        big,
        (0, int((cy - 0.5 * radius) * scale)),
        (int(cx * scale), int((cy + 0.5 * radius) * scale)),
        body_bgr,
        -1,
    )
    cv2.circle(big, (int((cx + 0.5) * scale), int((cy + 0.5) * scale)), int(radius * scale), ball_bgr, -1)
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (np.hypot(xx - cx, yy - cy) < radius).astype(np.uint8)
    return img, mask


def test_refine_tips_finds_ball_centres_to_a_tenth_of_a_pixel() -> None:
    r = 16.7
    truths = [(60.3, 70.6), (95.8, 64.25), (40.0, 30.9)]
    crops, balls = [], []
    for c in truths:
        img, mask = _ball_scene(c, r, (40, 120, 240), (150, 110, 60), (200, 200, 200))
        crops.append(img)
        # the model's mask is coarse: shifted by a pixel and a bit small
        balls.append(np.roll(cv2.erode(mask, np.ones((3, 3), np.uint8)), 1, axis=1))
    coarse = np.array(truths) + np.array([1.5, -1.2])
    centres, support, ok = refine_tips(crops, balls, np.arange(3), coarse, np.full(3, r))
    assert ok.all()
    np.testing.assert_allclose(centres, truths, atol=0.1)
    assert (support > 0.6).all()


def test_refine_tips_refuses_a_ball_without_contrast() -> None:
    r = 16.7
    img, mask = _ball_scene((60.0, 70.0), r, (120, 120, 120), (124, 122, 118), (121, 119, 123))
    _, _, ok = refine_tips([img], [mask], np.zeros(1, int), np.array([[60.0, 70.0]]), np.array([r]))
    assert not ok[0]
    # and a tip at the very corner of the view has no window to work in
    _, _, ok = refine_tips([img], [mask], np.zeros(1, int), np.array([[-25.0, -25.0]]), np.array([r]))
    assert not ok[0]
