"""The renderer: ground truth that matches the picture, any calibration, the frame-index code."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS
from sim.render import LABEL_FINGER, LABEL_MARKER, Bottle, Realism, Renderer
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


def test_a_ball_seen_from_the_side_is_a_cap_over_its_finger():
    """A straight finger seen from the side: its 7 mm body covers the lower part of its 8 mm ball; seen
    along it from above, the whole disc shows."""
    c = sim_calib()
    res = Renderer(c, realism=Realism.none()).render(HandConfig.zeros(), labels=True)
    i = FINGERS.index("F1")
    top, side = res.tips_share["top"][i], res.tips_share["front"][i]
    assert top > 0.97
    assert 0.55 < side < 0.85  # a cap: what the finger's body leaves of the disc
    lab = res.labels["front"]
    view = c.views["front"]  # F1 nearest to it
    u, v = view.project(res.pose.tips[i])
    r = c.marker_radius_mm / view.mm_per_px
    # above the centre (the tip points up, −z is up in this view) the ball, below it the finger's body
    assert lab[round(v - 0.6 * r), round(u)] == LABEL_MARKER + i
    assert lab[round(v + 0.8 * r), round(u)] == LABEL_FINGER + i


def test_visible_share_is_the_seen_part_of_the_balls_own_silhouette():
    c = sim_calib()
    r = Renderer(c, realism=Realism.none())
    cfg = HandModel().random_config(np.random.default_rng(11))
    res = r.render(cfg, labels=True)
    for name, view in c.views.items():
        share = res.tips_share[name]
        assert ((share >= 0) & (share <= 1)).all()
        assert (res.tips_visible[name] == (share >= 0.5)).all()
        for i in range(6):
            seen = np.count_nonzero(res.labels[name] == LABEL_MARKER + i)
            r_px = c.marker_radius_mm / view.mm_per_px
            # the seen pixels over a whole disc's: the share, to the disc's rim
            assert seen / (np.pi * r_px**2) == pytest.approx(share[i], abs=0.06), (name, i)


def test_nearer_fingers_hide_farther_ones_in_true_depth():
    """In the front view (looking along −y) F1 is nearest and F4 farthest: where their silhouettes overlap
    the label is the nearer finger's."""
    c = sim_calib()
    cfg = HandConfig.from_degrees(theta=(80, 80, 80, 80, 0, 0))
    res = Renderer(c, realism=Realism.none()).render(cfg, labels=True)
    view = c.views["front"]
    lab = res.labels["front"]
    near, far = FINGERS.index("F1"), FINGERS.index("F4")
    d_near = view.depth(res.pose.centrelines[near]).mean()
    d_far = view.depth(res.pose.centrelines[far]).mean()
    assert d_near < d_far
    uv = np.round(view.project(res.pose.centrelines[far][5:-2])).astype(int)
    # the far finger's centreline pixels are mostly the near finger's: it is in front
    owners = lab[uv[:, 1], uv[:, 0]]
    assert np.mean((owners == LABEL_FINGER + near) | (owners == LABEL_MARKER + near)) > 0.5


@pytest.mark.parametrize("calib_file", ["sim.toml", "sim_pinhole.toml"])
def test_tips_land_where_the_views_model_projects_them(calib_file):
    from vision.calib import load_calib

    c = load_calib(default_calib_path().parent / calib_file)
    res = Renderer(c, realism=Realism.none()).render(HandConfig.from_degrees(theta=(10,) * 6), labels=True)
    for name, view in c.views.items():
        uv = view.project(res.pose.tips)
        assert res.tips_px[name] == pytest.approx(view.to_composite(uv))
        for i in np.flatnonzero(res.tips_share[name] > 0.9):
            # the ball's label centroid is its projected centre, to a fraction of a pixel
            ys, xs = np.nonzero(res.labels[name] == LABEL_MARKER + i)
            assert np.hypot(xs.mean() - uv[i, 0], ys.mean() - uv[i, 1]) < 0.35, (name, i)


def test_no_collar_is_painted_at_the_finger_bases():
    """Where a finger meets its palm actuator the pixels belong to the finger or the actuator, with the
    silicone's colour: no dark band the geometry does not have."""
    c = sim_calib()
    res = Renderer(c, realism=Realism.none()).render(HandConfig.zeros(), labels=True)
    view = c.views["left"]
    for i in range(6):
        base = res.pose.centrelines[i][1]
        u, v = np.round(view.project(base)).astype(int)
        if res.labels["left"][v, u] != LABEL_FINGER + i:
            continue  # hidden by another part
        x, y = view.to_composite(np.array([u, v], float)).astype(int)
        b, g, r = res.image[y, x].astype(int)
        assert min(b, g, r) > 100 and max(b, g, r) - min(b, g, r) < 40, (FINGERS[i], (b, g, r))


def test_varied_lighting_and_tank_background_are_options():
    c = sim_calib()
    cfg = HandConfig.zeros()
    plain = Renderer(c, realism=Realism.none(), seed=1).render(cfg).image.astype(int)
    lit = Renderer(c, realism=replace(Realism.none(), light_jitter=0.5), seed=1).render(cfg).image.astype(int)
    tank = Renderer(c, realism=replace(Realism.none(), tank=True), seed=1).render(cfg).image.astype(int)
    assert np.abs(lit - plain).mean() > 0.3  # the hand lit from elsewhere
    assert np.abs(tank - plain).mean() > 1.0  # caustics and particles behind it
