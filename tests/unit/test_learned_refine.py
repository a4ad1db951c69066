"""The learned detector's batched full-resolution refinement (vision.learned.refine)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vision.learned.refine import _split_kernel, refine_balls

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


def test_refine_balls_finds_ball_centres_to_a_tenth_of_a_pixel() -> None:
    r = 16.7
    truths = [(60.3, 70.6), (95.8, 64.25), (40.0, 30.9)]
    crops, balls = [], []
    for c in truths:
        img, mask = _ball_scene(c, r, (40, 120, 240), (150, 110, 60), (200, 200, 200))
        crops.append(img)
        # the model's mask is coarse: shifted by a pixel and a bit small
        balls.append(np.roll(cv2.erode(mask, np.ones((3, 3), np.uint8)), 1, axis=1))
    coarse = np.array(truths) + np.array([1.5, -1.2])
    got = refine_balls(crops, balls, np.arange(3), coarse, np.full(3, r))
    assert got.ok.all()
    np.testing.assert_allclose(got.centres, truths, atol=0.1)
    assert (got.support > 0.6).all()


def test_refine_balls_refuses_a_ball_without_contrast() -> None:
    r = 16.7
    img, mask = _ball_scene((60.0, 70.0), r, (120, 120, 120), (124, 122, 118), (121, 119, 123))
    got = refine_balls([img], [mask], np.zeros(1, int), np.array([[60.0, 70.0]]), np.array([r]))
    assert not got.ok[0]
    # and a tip at the very corner of the view has no window to work in
    got = refine_balls([img], [mask], np.zeros(1, int), np.array([[-25.0, -25.0]]), np.array([r]))
    assert not got.ok[0]


def _shaded_ball_scene(centre, radius, finger_side: int, size=(160, 140)):
    """A view with the renderer's ball: darker toward its outline (its lit middle 0.72 radii, off
    centre), on water, a bright finger leaving it to the right (``finger_side`` +1) or the left (−1)."""
    w, h = size
    s = 16
    orange = np.array([0.0, 140.0, 255.0])
    big = np.zeros((h * s, w * s, 3), np.uint8)
    big[:] = (118, 104, 52)
    cx, cy = ((c + 0.5) * s for c in centre)
    r = radius * s
    x_end = w * s if finger_side > 0 else 0
    cv2.rectangle(
        big,
        (int(min(cx, x_end)), int(cy - 0.8 * r)),
        (int(max(cx, x_end)), int(cy + 0.8 * r)),
        (165, 174, 174),
        -1,
    )
    cv2.circle(big, (int(cx), int(cy)), int(r), tuple(0.78 * orange), -1)
    cv2.circle(big, (int(cx - r / 8), int(cy - r / 8)), int(0.72 * r), tuple(orange), -1)
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[0:h, 0:w]
    return img, (np.hypot(xx - centre[0], yy - centre[1]) < radius).astype(np.uint8)


def test_refine_balls_centre_does_not_move_with_the_side_its_finger_leaves() -> None:
    # split against the lit middle, the edge sat deeper in the ball on the water's side than on the
    # finger's, so every centre moved ~0.06 px toward its finger
    r = 16.7
    truths = np.array([(60.3, 70.6), (75.8, 64.25), (70.0, 60.9), (64.45, 68.1)])
    shift = {}
    for side in (1, -1):
        scenes = [_shaded_ball_scene(c, r, side) for c in truths]
        got = refine_balls(
            [s[0] for s in scenes],
            [s[1] for s in scenes],
            np.arange(4),
            truths + np.array([0.8, -0.6]),
            np.full(4, r),
        )
        assert got.ok.all()
        shift[side] = float(np.mean(got.centres[:, 0] - truths[:, 0]))
    assert abs(shift[1] - shift[-1]) < 0.03


def test_split_kernel_is_the_matrix_product_it_replaced() -> None:
    rng = np.random.default_rng(3)
    t_n, side = 5, 9
    win8 = rng.integers(0, 256, (t_n, 3, side, side), dtype=np.uint8)
    affine = rng.normal(0.0, 0.01, (t_n, 4, 4)).astype(np.float32)
    affine[:, :2, 3] = 0.5 + rng.normal(0.0, 0.5, (t_n, 2))
    norms = rng.uniform(100.0, 5000.0, (t_n, 2)).astype(np.float32)
    valid = rng.random((t_n, side, side)) > 0.2
    ok = np.array([True, True, False, True, True])
    x1 = np.ones((t_n, 4, side * side), np.float32)
    x1[:, :3] = win8.reshape(t_n, 3, -1)
    lin = np.matmul(affine, x1)
    alpha = lin[:, :2]
    cost = lin[:, 2:] - norms[:, :, None] * (alpha * alpha)
    s = np.where(cost[:, 1] < cost[:, 0], alpha[:, 1], alpha[:, 0]).reshape(t_n, side, side)
    want = (s > 0.5) & valid & ok[:, None, None]
    got = _split_kernel(win8, affine, norms, valid, ok).astype(bool)
    assert 0.2 < want.mean() < 0.8  # both sides of the split are exercised
    # float32 in another order: only a pixel on the half-way point itself may come out either way
    differ = got != want
    assert np.all(np.abs(s[differ] - 0.5) < 1e-5)


def test_windows_are_the_views_pixels_at_their_origins() -> None:
    from vision.learned.refine import _windows

    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)
    # views as the detector reads them: slices of the frame, some flipped (negative strides)
    crops = [frame[:120, :150], frame[100:220, 200:350][::-1, ::-1], frame[50:170, 10:140][:, ::-1]]
    balls = [rng.integers(0, 2, c.shape[:2], dtype=np.uint8) for c in crops]
    view_of = rng.integers(0, 3, 40)
    origin = np.stack([rng.integers(-40, 150, 40), rng.integers(-40, 120, 40)], 1)  # some past the edges
    side = 17
    win, mask, valid = _windows(crops, balls, view_of, origin, side)
    for t in range(40):
        crop, ball = crops[view_of[t]], balls[view_of[t]]
        pad = 200  # wider than any window reaches past the view
        big = np.zeros((crop.shape[0] + 2 * pad, crop.shape[1] + 2 * pad, 3), np.uint8)
        big[pad:-pad, pad:-pad] = crop
        bm = np.zeros(big.shape[:2], np.int16)
        bm[pad:-pad, pad:-pad] = ball
        bm[:pad] = bm[-pad:] = bm[:, :pad] = bm[:, -pad:] = -1  # outside the view
        x, y = origin[t] + pad
        np.testing.assert_array_equal(win[t], np.moveaxis(big[y : y + side, x : x + side], -1, 0))
        np.testing.assert_array_equal(mask[t], bm[y : y + side, x : x + side] > 0)
        np.testing.assert_array_equal(valid[t], bm[y : y + side, x : x + side] >= 0)


def _half_hidden_ball_scene(centre, radius, size=(160, 140)):
    """A view with a ball whose lower half a finger passing in front of it hides (the finger drawn after
    the ball); the ball's visible pixels (h, w) uint8 as the model's mask."""
    w, h = size
    s = 16
    big = np.zeros((h * s, w * s, 3), np.uint8)
    big[:] = (118, 104, 52)
    cx, cy = ((c + 0.5) * s for c in centre)
    r = radius * s
    cv2.circle(big, (int(cx), int(cy)), int(r), (40, 120, 240), -1)
    # the finger in front: a band across the ball from a fifth of a radius above its centre down
    cv2.rectangle(big, (0, int(cy - 0.2 * r)), (w * s, int(cy + 1.3 * r)), (200, 200, 200), -1)
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[0:h, 0:w]
    seen = (np.hypot(xx - centre[0], yy - centre[1]) < radius) & (yy < centre[1] - 0.2 * radius)
    return img, seen.astype(np.uint8)


def test_refine_balls_finds_a_half_hidden_balls_centre_from_its_visible_parts_middle() -> None:
    # the keypoint of a half-hidden ball sits in the middle of what is seen, ~0.55 radii above the
    # centre: the fixed-radius fit from there alone wanders off along the cap with little support
    r = 16.7
    truths = np.array([(60.3, 70.6), (95.8, 64.25), (70.0, 60.9)])
    scenes = [_half_hidden_ball_scene(c, r) for c in truths]
    seen_middle = []
    for _, seen in scenes:
        ys, xs = np.nonzero(seen)
        seen_middle.append((xs.mean(), ys.mean()))
    keypoints = np.array(seen_middle)
    assert (np.hypot(*(keypoints - truths).T) > 0.45 * r).all()
    args = ([s[0] for s in scenes], [s[1] for s in scenes], np.arange(3), keypoints, np.full(3, r))
    got = refine_balls(*args)
    assert got.ok.all()
    np.testing.assert_allclose(got.centres, truths, atol=0.3)
    assert (got.support >= 0.3).all()
    # without the re-seeding, the fits end far off the centres
    plain = refine_balls(*args, retry_below=0.0)
    assert (np.hypot(*(plain.centres - truths).T) > 3.0).all()
    assert (plain.support < 0.3).all()


def test_refine_balls_fits_half_hidden_balls_with_the_radius_the_whole_balls_show() -> None:
    # the balls look 0.6 px larger than the calibration says (blur, anti-aliasing): fitted with the
    # calibration's circle, a half-hidden ball's centre is pulled toward its visible cap
    r, seen_r = 16.7, 17.3
    whole = [(60.3, 70.6), (95.8, 64.25), (40.0, 30.9)]
    hidden = [(70.0, 60.9), (64.45, 68.1)]
    scenes = [_ball_scene(c, seen_r, (40, 120, 240), (150, 110, 60), (200, 200, 200)) for c in whole]
    scenes += [_half_hidden_ball_scene(c, seen_r) for c in hidden]

    def errors(batch: list, truths: list) -> np.ndarray:
        coarse = np.array(truths) + np.array([0.8, 0.8])
        fit = refine_balls(
            [s[0] for s in batch],
            [s[1] for s in batch],
            np.arange(len(batch)),
            coarse,
            np.full(len(batch), r),
        )
        assert fit.ok.all()
        return np.hypot(*(fit.centres - np.array(truths)).T)

    # with whole balls in the frame, their outlines measure the radius the hidden ones are fitted with
    assert (errors(scenes, whole + hidden) < 0.2).all()
    # alone, the hidden balls keep the calibration's radius and their centres are off
    assert (errors(scenes[3:], hidden) > 0.4).all()


def test_histogram_median_is_numpys() -> None:
    from vision.learned.refine import _hist_median

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 10, 11, 200, 201):
        v = rng.integers(0, 256, n)
        assert _hist_median(np.bincount(v, minlength=256), n) == np.median(v)
    assert _hist_median(np.zeros(256, np.int64), 0) == 0.0


def test_three_surrounding_colours_are_found_apart() -> None:
    from vision.learned.refine import _k_means

    rng = np.random.default_rng(2)
    colours = np.array([(118.0, 104.0, 52.0), (165.0, 174.0, 174.0), (121.0, 127.0, 127.0)])
    counts = (60, 30, 12)  # water, the finger's body, its thin rim
    px = np.concatenate([c + rng.normal(0, 2.0, (n, 3)) for c, n in zip(colours, counts, strict=True)])
    pts = np.zeros((2, 3, 120), np.float32)
    weight = np.zeros((2, 120), np.float32)
    pts[0, :, : len(px)] = px.T
    weight[0, : len(px)] = 1.0
    got = _k_means(pts, weight, 3)
    for c in colours:  # each colour has a cluster within a few grey levels
        assert np.abs(got[0] - c).max(axis=1).min() < 4.0
    assert np.all(got[1] == 0.0)  # an empty window has no clusters


def test_refine_balls_fits_each_ball_of_a_pinhole_view_with_its_own_radius() -> None:
    # in a pinhole view a ball's radius changes with its depth: 1.25 and 0.88 times the view's radius
    # at the hand's origin here; shaded balls (their rims darker) beside a finger, touching pairs included
    from vision.learned.refine import refine_balls

    nominal = 15.4
    truths = np.array([(60.3, 70.6), (75.8, 64.25), (70.0, 60.9), (64.45, 68.1)])
    seen_r = np.array([1.25, 1.25, 0.88, 0.88]) * nominal
    scenes = [_shaded_ball_scene(c, r, 1) for c, r in zip(truths, seen_r, strict=True)]
    args = ([s[0] for s in scenes], [s[1] for s in scenes], np.arange(4), truths + np.array([1.5, -1.2]))
    ranges = np.tile([0.77 * nominal, 1.36 * nominal], (4, 1))
    got = refine_balls(*args, np.full(4, nominal), radius_range=ranges)
    assert got.ok.all()
    assert (np.hypot(*(got.centres - truths).T) < 0.15).all()
    np.testing.assert_allclose(got.radius, seen_r, atol=0.6)
    # with the view's one radius the large balls' split and fit fall apart
    plain = refine_balls(*args, np.full(4, nominal))
    assert (np.hypot(*(plain.centres[:2] - truths[:2]).T) > 0.5).all()


def test_refine_balls_writes_each_clean_windows_split_into_the_ball_masks() -> None:
    from vision.learned.refine import refine_balls

    r = 16.7
    img, truth_mask = _ball_scene((60.3, 70.6), r, (40, 120, 240), (150, 110, 60), (200, 200, 200))
    model = np.roll(cv2.dilate(truth_mask, np.ones((5, 5), np.uint8)), 2, axis=1)  # coarse: 2 px off
    masks = [model > 0]
    got = refine_balls([img], [model], np.zeros(1, int), np.array([[61.0, 70.0]]), np.full(1, r), masks=masks)
    assert got.ok.all()
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    d = np.hypot(xx - 60.3, yy - 70.6)
    # the ball's pixels from the frame's colours: whole inside, nothing a pixel beyond its edge
    assert masks[0][d < r - 1.0].all() and not masks[0][(d > r + 1.0) & (d < r + 8.0)].any()
    assert model[70, 60 + round(r) + 3] == 1  # the model's mask is left alone
