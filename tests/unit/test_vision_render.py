"""The renderer: ground truth that matches the picture, any calibration, the frame-index code."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS
from sim.render import LABEL_MARKER, Bottle, Realism, Renderer
from vision.calib import Calibration, default_calib_path, sim_calib
from vision.framecode import draw_frame_code, read_frame_code


def _orange(img: np.ndarray, xy: np.ndarray, radius: float = 6.0) -> bool:
    """Most of a small disk around ``xy`` is marker orange."""
    x, y = (round(v) for v in xy)
    r = int(radius)
    patch = img[y - r : y + r + 1, x - r : x + r + 1].reshape(-1, 3).astype(int)
    b, g, red = patch.T
    return bool(np.mean((red > 150) & (g > 60) & (g < 210) & (b < 110)) > 0.3)


def test_visible_tips_are_drawn_where_the_truth_says():
    c = sim_calib()
    r = Renderer(c, realism=Realism.none())
    res = r.render(HandConfig.from_degrees(theta=(20, 30, 40, 50, 30, 30)), labels=True)
    assert res.image.shape == (960, 1280, 3)
    for name in c.views:
        for i in range(6):
            if res.tips_visible[name][i]:
                assert _orange(res.image, res.tips_px[name][i]), (name, FINGERS[i])
    # the top view sees every tip of a slightly bent hand
    assert res.tips_visible["top"].all()
    assert res.finger_mask("top", "F1").any()


def test_default_rendering_is_not_a_perfect_drawing():
    c = sim_calib()
    cfg = HandConfig.zeros()
    clean = Renderer(c, realism=Realism.none()).render(cfg).image.astype(int)
    a = Renderer(c, seed=1).render(cfg).image.astype(int)
    b = Renderer(c, seed=2).render(cfg).image.astype(int)
    assert np.abs(a - clean).mean() > 1.0  # noise, blur and lighting are on by default
    assert np.abs(a - b).mean() > 1.0


def test_another_calibration_renders_alike():
    data = tomllib.loads(default_calib_path().read_text())
    data["views"]["left"]["flip"] = "vertical"
    data["views"]["left"]["mm_per_px"] = 0.6
    data["views"]["left"]["origin_px"] = [170.0, 330.0]
    c = Calibration.from_dict(data)
    res = Renderer(c, realism=Realism.none()).render(HandConfig.zeros(), labels=True)
    view = c.views["left"]
    expect = view.to_composite(view.project(res.pose.tips))
    assert res.tips_px["left"] == pytest.approx(expect)
    for i in range(6):
        if res.tips_visible["left"][i]:
            assert _orange(res.image, expect[i])
            uv = np.round(view.project(res.pose.tips[i])).astype(int)
            assert res.labels["left"][uv[1], uv[0]] == LABEL_MARKER + i


def test_bottle_hides_part_of_the_hand():
    c = sim_calib()
    r = Renderer(c, realism=Realism.none())
    cfg = HandConfig.from_degrees(theta=(60, 60, 60, 60, 20, 20))
    free = r.render(cfg, labels=True)
    hidden = r.render(cfg, bottle=Bottle(label_z_mm=(100.0, 180.0)), labels=True)
    seen_free = sum(int(v.sum()) for v in free.tips_visible.values())
    seen_hidden = sum(int(v.sum()) for v in hidden.tips_visible.values())
    assert seen_hidden < seen_free


def test_frame_code_round_trip_and_damage():
    c = sim_calib()
    img = np.full((960, 1280, 3), 90, np.uint8)
    for index in (0, 1, 4321, 2**24 - 1):
        draw_frame_code(img, c.frame_code, index)
        assert read_frame_code(img, c.frame_code) == index
    img[880:930, 1000:1100] = 255 - img[880:930, 1000:1100]
    assert read_frame_code(img, c.frame_code) is None
    assert read_frame_code(np.zeros((960, 1280, 3), np.uint8), c.frame_code) is None


def test_realism_options_change_the_picture():
    c = sim_calib()
    cfg = HandModel().random_config(np.random.default_rng(3))
    base = Renderer(c, seed=5).render(cfg).image.astype(float)
    murky = Renderer(c, seed=5, realism=Realism.noisy()).render(cfg).image.astype(float)
    assert murky.std() != pytest.approx(base.std(), rel=1e-3)
    assert np.abs(murky - base).mean() > 3.0


def _arc(n: int, bend_rad: float, radius_px: float, squash: float = 1.0) -> np.ndarray:
    """Points (n, 2) along a circular arc turning by ``bend_rad``, its y squashed (a foreshortened view)."""
    a = np.linspace(0.0, bend_rad, n)
    xy = np.stack([radius_px * np.sin(a), radius_px * (1.0 - np.cos(a)) * squash], -1)
    return xy + 60.0


@pytest.mark.parametrize(
    "xy",
    [
        _arc(15, 1e-9, 1e9),  # straight
        _arc(15, 1.2, 120.0),  # a bent finger seen square on
        _arc(15, 1.7, 95.0, squash=0.15),  # seen nearly along its bending plane: a tight turn
        _arc(38, 2.38, 7.26),  # finely sampled but curving tighter than the radius: the inner side folds
        _arc(40, 3.0, 60.0, squash=0.2),  # a hairpin: the outline overlaps itself
        np.repeat([[80.0, 80.0]], 15, axis=0),  # seen end on: every point in one place
    ],
    ids=["straight", "bent", "foreshortened", "tight", "hairpin", "end-on"],
)
def test_tube_outline_shortcut_fills_the_same_pixels(xy):
    import cv2

    from sim.render import _RIM_WIDENING_PX, _fill_tube, _tube_shape, _tube_shapes

    r = 14.6
    full = np.zeros((260, 260), np.uint8)
    _fill_tube(full, xy, r, 255, cv2.LINE_8)
    poly, disks, points = _tube_shape(xy, r)
    fast = np.zeros_like(full)
    if poly is not None:
        cv2.fillPoly(fast, [poly], 255, cv2.LINE_8, 4)
    for q in disks.tolist():
        cv2.circle(fast, tuple(q), round(r * 16), 255, -1, cv2.LINE_8, 4)
    assert len(disks) <= len(points)
    # every pixel of the full silhouette but a few on its rim: no holes where the outline folds
    area = np.count_nonzero(full)
    assert np.count_nonzero(fast[full > 0] == 0) <= 0.005 * area
    # and beyond it at most the band the outline is widened by, along both sides
    length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    assert np.count_nonzero(full[fast > 0] == 0) <= 2 * length * (_RIM_WIDENING_PX + 0.05) + 0.005 * area
    # worked out beside another tube, it comes out the same
    batched = _tube_shapes(np.stack([xy[::-1] * 0.5, xy]), np.array([2.0 * r, r]))[1]
    for a, b in zip(batched, (poly, disks, points), strict=True):
        assert (a is None and b is None) or np.array_equal(a, b)
