"""Colour detection: sub-pixel tip centres, overlapping balls split, one Detector interface."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kinematics.model import HandModel
from sim.render import Renderer
from vision.calib import sim_calib
from vision.detect import (
    ColourDetector,
    Detector,
    find_disks,
    fit_disk,
    fit_disks,
    median_offset,
    outline_offset,
)


def test_colour_detector_is_a_detector():
    assert isinstance(ColourDetector(), Detector)


def test_tip_centres_are_sub_pixel_on_rendered_frames():
    c = sim_calib()
    r = Renderer(c, seed=4)
    det = ColourDetector()
    rng = np.random.default_rng(11)
    errors, missed = [], 0
    for _ in range(4):
        res = r.render(HandModel().random_config(rng), labels=True)
        d = det.detect(res.image, c)
        for name, view in c.views.items():
            got = np.array([t.uv for t in d.views[name].tips]).reshape(-1, 2)
            truth = view.from_composite(res.tips_px[name])[res.tips_visible[name]]
            for p in truth:
                dist = np.hypot(*(got - p).T) if len(got) else np.array([np.inf])
                if dist.min() < 3.0:
                    errors.append(dist.min())
                else:
                    missed += 1  # a ball more than half hidden may leave too little circle to fit
            assert d.views[name].body is not None and d.views[name].body.shape == view.size[::-1]
    assert missed <= 0.05 * (len(errors) + missed)
    assert np.median(errors) < 0.3


def test_two_overlapping_balls_are_split():
    mask = np.zeros((120, 160), np.uint8)
    cv2.circle(mask, (60, 60), 20, 255, -1)
    cv2.circle(mask, (88, 66), 20, 255, -1)
    found = sorted(find_disks(mask, 20.5), key=lambda t: t[0][0])
    assert len(found) == 2
    assert found[0][0] == pytest.approx([60, 60], abs=0.6)
    assert found[1][0] == pytest.approx([88, 66], abs=0.6)


def test_fit_disk_ignores_an_occluder():
    ang = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    pts = np.stack([50 + 15 * np.cos(ang), 40 + 15 * np.sin(ang)], -1)
    keep = pts[:, 0] < 58  # a finger in front cuts the right part off with a straight edge
    edge = np.stack([np.full(30, 58.0), np.linspace(28, 52, 30)], -1)
    c, support = fit_disk(np.vstack([pts[keep], edge]), 15.0, np.array([47.0, 40.0]))
    assert c == pytest.approx([50, 40], abs=0.2)
    assert 0.5 < support < 0.9


def test_batched_tip_fits_equal_one_by_one():
    rng = np.random.default_rng(3)
    points, seeds, radii = [], [], []
    for k in range(7):
        r = rng.uniform(10, 20)
        ang = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(20, 300)))
        c = rng.uniform(30, 70, 2)
        pts = c + r * np.stack([np.cos(ang), np.sin(ang)], -1) + rng.normal(0, 0.3, (len(ang), 2))
        points.append(pts)
        seeds.append(c + rng.normal(0, 2, 2) if k else c + 40)  # the first seed has no circle near it
        radii.append(r)
    centres, supports = fit_disks(points, np.array(radii), np.array(seeds))
    for k in range(len(points)):
        c, s = fit_disk(points[k], radii[k], seeds[k])
        assert centres[k] == pytest.approx(c, abs=1e-9)
        assert supports[k] == pytest.approx(s, abs=1e-12)
    assert supports[0] == 0.0


def test_colour_masks_of_the_hand_box_equal_the_whole_view():
    c = sim_calib()
    frame = Renderer(c, seed=5).render(HandModel().random_config(np.random.default_rng(2))).image
    det = ColourDetector()
    got = det.detect(frame, c)
    lo, hi = det._marker_range(c)
    t = det.t
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    for name, view in c.views.items():
        hsv = cv2.cvtColor(view.crop(frame), cv2.COLOR_BGR2HSV)  # the whole view, mirror undone
        body = cv2.inRange(hsv, np.array([0, 0, t.body_v_min]), np.array([179, t.body_s_max, 255])) > 0
        marker = cv2.morphologyEx(cv2.inRange(hsv, lo, hi), cv2.MORPH_OPEN, kernel) > 0
        assert body.any() and marker.any()
        assert np.array_equal(got.views[name].body, body)
        assert np.array_equal(got.views[name].marker, marker)


def _outline(centre: tuple[float, float], radius: float) -> np.ndarray:
    """The outline points (N, 2) of a disk mask drawn 16× finer and area-averaged, thresholded at half."""
    s = 16
    big = np.zeros((100 * s, 100 * s), np.uint8)
    cv2.circle(big, (int((centre[0] + 0.5) * s), int((centre[1] + 0.5) * s)), int(radius * s), 255, -1)
    mask = (cv2.resize(big, (100, 100), interpolation=cv2.INTER_AREA) > 127).astype(np.uint8)
    cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return np.vstack([c.reshape(-1, 2) for c in cs]).astype(float)


def test_outline_offset_is_how_far_whole_balls_outlines_lie_outside_the_fit_circle():
    centres = np.array([(40.3, 50.6), (55.8, 44.25), (50.0, 60.9), (47.2, 52.3)])
    points = [_outline(tuple(c), 17.3) for c in centres]  # seen 0.6 px larger than the 16.7 px calibrated
    fit_r = np.full(4, 16.7 - 0.5)
    assert outline_offset(points, centres, fit_r, np.ones(4)) == pytest.approx(0.6, abs=0.1)
    # partial fits do not count, and two whole balls are too few to go by
    assert outline_offset(points, centres, fit_r, np.array([1.0, 1.0, 0.5, 0.4])) == 0.0
    assert median_offset([0.6, 0.7]) == 0.0
    assert median_offset([0.6, 0.7, 5.0, 4.0]) == 1.5  # clipped


@pytest.mark.parametrize("share", [0.35, 0.45, 0.6])
def test_a_cap_of_a_ball_is_fitted_from_its_arc(share):
    """A ball whose lower part a finger covers (a cap cut by a straight edge) is found at its centre: the
    fit does not stay at the cap's centroid, which lies well inside the visible part."""
    r = 16.7  # px: an 8 mm ball at 0.48 mm/px
    # the chord's distance from the centre that leaves ``share`` of the disc (a circular segment's area)
    ds = np.linspace(-r, r, 4001)
    seg = (r * r * np.arccos(ds / r) - ds * np.sqrt(r * r - ds * ds)) / (np.pi * r * r)
    cut = float(ds[np.argmin(np.abs(seg - share))])
    mask = np.zeros((90, 90), np.uint8)
    centre = np.array([45.3, 40.6])
    cv2.circle(
        mask, (round(centre[0] * 16), round(centre[1] * 16)), round((r + 0.5) * 16), 255, -1, cv2.LINE_8, 4
    )
    mask[int(np.ceil(centre[1] + cut)) :] = 0  # the finger's body below the chord
    ys, xs = np.nonzero(mask)
    assert np.hypot(xs.mean() - centre[0], ys.mean() - centre[1]) > 0.3 * r * (1 - share)  # a real cap
    found = find_disks(mask, r + 0.5)
    assert len(found) == 1
    assert np.hypot(*(found[0][0] - centre)) < 1.0


def test_caps_on_rendered_frames_are_found_by_visible_share():
    """On frames of the ray-cast camera, balls showing 30 % or more of their disc are found at their centre
    (within 1 mm at the ball), in every bin of visible share."""
    from evaluation.ball_rates import BallRates

    c = sim_calib()
    r = Renderer(c, seed=9)
    det = ColourDetector()
    rates = BallRates(c)
    rng = np.random.default_rng(5)
    for _ in range(6):
        res = r.render(HandModel().random_config(rng))
        rates.add(res, det.detect(res.image, c))
    report = rates.report()
    assert report["≥ 90 %"]["balls"] > 20 and report["50–90 %"]["balls"] > 40
    assert report["≥ 90 %"]["rate"] >= 0.97
    assert report["50–90 %"]["rate"] >= 0.93
    if report["30–50 %"]["balls"] >= 10:
        assert report["30–50 %"]["rate"] >= 0.8
