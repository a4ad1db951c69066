"""The learned detector's batched full-resolution refinement (vision.learned.refine)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vision.detect import fit_disk
from vision.learned.refine import fit_disks, refine_tips

pytestmark = pytest.mark.timeout(30)


def _arc(rng: np.random.Generator, centre: np.ndarray, radius: float, n: int, share: float) -> np.ndarray:
    """Contour-like points: an arc of ``share`` of the circle, pixel noise, and a few stray points."""
    start = rng.uniform(0, 2 * np.pi)
    a = start + np.linspace(0, 2 * np.pi * share, n)
    pts = centre + radius * np.stack([np.cos(a), np.sin(a)], 1) + rng.normal(0, 0.3, (n, 2))
    stray = centre + rng.uniform(-2 * radius, 2 * radius, (n // 10, 2))
    return np.vstack([pts, stray])


def test_fit_disks_is_fit_disk_for_many_circles() -> None:
    rng = np.random.default_rng(3)
    points, radii, seeds = [], [], []
    for k in range(40):
        r = rng.uniform(6, 20)
        c = rng.uniform(30, 200, 2)
        n = int(rng.integers(3, 400))  # some too short to fit, some above the 120-point subsampling
        points.append(_arc(rng, c, r, n, rng.uniform(0.2, 1.0)) if k % 7 else np.zeros((0, 2)))
        radii.append(r)
        seeds.append(c + rng.normal(0, 2.0, 2))
    ids = np.repeat(np.arange(len(points)), [len(p) for p in points])
    centres, support = fit_disks(np.concatenate(points), ids, len(points), np.array(radii), np.array(seeds))
    for p, r, s, c, sup in zip(points, radii, seeds, centres, support, strict=True):
        want_c, want_sup = fit_disk(p, r, s) if len(p) else (s, 0.0)
        np.testing.assert_allclose(c, want_c, atol=1e-9)
        assert sup == pytest.approx(want_sup)
    assert (support > 0.5).sum() >= 10 and (support == 0).sum() >= 5  # both kinds were exercised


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
