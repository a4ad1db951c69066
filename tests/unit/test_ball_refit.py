"""A ball's outline through the camera model (vision.outline), the refit of caps with it (vision.ball_refit),
and the simulated camera drawing balls with that outline."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics import HandModel
from sim.render import Realism, Renderer, pixel_rays
from sim.scene import LABEL_MARKER
from vision.ball_refit import refit_balls
from vision.calib import load_calib, ortho_calib_path, pinhole_calib_path
from vision.outline import outline_shapes, projected_outline
from vision.transmit import TipPrior


@pytest.fixture(scope="module")
def pinhole():
    return load_calib(pinhole_calib_path())


def _ray_distance(view, uv: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Distance (N,) mm of the rays of pixels ``uv`` (N, 2) from a hand point (3,)."""
    o, d = view.rays(uv)
    w = centre - o
    along = (w * d).sum(axis=1)
    return np.sqrt(np.maximum((w * w).sum(axis=1) - along**2, 0.0))


@pytest.mark.parametrize("name", ["left", "top", "front"])
def test_the_projected_outline_is_where_the_rays_graze_the_ball(pinhole, name):
    """Points on the predicted outline (its centre, its round map undone) back-project to rays that pass
    the ball's centre at its radius, within 0.5 %: off the optical axis and through the lens distortion."""
    view = pinhole.views[name]
    centres = np.array([[0.0, 0.0, 60.0], [25.0, -30.0, 110.0], [-40.0, 20.0, 20.0]])
    offsets, shapes, rho = outline_shapes(view, centres, np.full(3, 8.0))
    a = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    circle = np.stack([np.cos(a), np.sin(a)], axis=1)
    for p, off, shape, r in zip(centres, offsets, shapes, rho, strict=True):
        mid = view.project(p) + off
        outline = mid + (r * circle) @ np.linalg.inv(shape).T
        assert _ray_distance(view, outline, p) == pytest.approx(np.full(24, 8.0), rel=5e-3)
    # off the axis the outline is no circle: its map stretches one way more than the other
    assert np.ptp(np.linalg.eigvalsh(shapes[0])) > 0.01


def test_an_orthographic_outline_is_a_circle_about_the_projection():
    view = next(iter(load_calib(ortho_calib_path()).views.values()))
    off, shape, r = projected_outline(view, np.array([5.0, 10.0, 40.0]), 8.0)
    assert off == pytest.approx([0.0, 0.0])
    assert shape == pytest.approx(np.eye(2))
    assert r == pytest.approx(8.0 / view.mm_per_px)


def _silhouette(view, centre: np.ndarray, radius_mm: float) -> np.ndarray:
    """The pixels (h, w) bool whose rays meet a ball: its exact silhouette."""
    o, d = pixel_rays(view)
    w = centre - o
    along = (w * d).sum(axis=1)
    dist2 = (w * w).sum(axis=1) - along**2
    width, height = view.size
    return (dist2 < radius_mm**2).reshape(height, width)


def test_a_cap_is_refitted_to_its_centre_from_a_start_a_millimetre_off(pinhole):
    """A ball 40 % covered (its silhouette cut by a straight edge, as its finger cuts it), started from a
    3D centre 1 mm off: the fit with the model's outline lands on the true centre's pixel."""
    view = pinhole.views["left"]
    centre = np.array([20.0, -15.0, 70.0])
    mask = _silhouette(view, centre, 8.0)
    uv = view.project(centre)
    _, _, r = projected_outline(view, centre, 8.0)
    ys, _ = np.mgrid[: mask.shape[0], : mask.shape[1]]
    cap = mask & (ys < uv[1] + 0.2 * r)  # the lower 40 % of the disc hidden
    assert 0.5 < cap.sum() / mask.sum() < 0.7
    start = centre + np.array([0.0, 0.6, 0.8])
    (fit,) = refit_balls([(view, cap, start)], 8.0, max_shift_mm=1.5)
    assert fit is not None
    assert np.hypot(*(fit.uv - uv)) < 0.15
    # the same cap fitted from where it is hidden: nothing there to fit
    (none,) = refit_balls([(view, cap & (ys > uv[1] + 2 * r), start)], 8.0)
    assert none is None


def _rim_cut(
    view, centre: np.ndarray, radius_mm: float, cut_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A whole ball in ``view`` with its lower rim covered by its finger in front, as a bent finger's side
    view shows it: across the finger's width (7 of the ball's 8 mm) the outline runs ``cut_px`` inside the
    circle. Returns the ball's mask (h, w) bool, an image of it (h, w, 3) uint8 (the ball's colour over
    dark water, each pixel's share of ball from 4 × 4 rays: anti-aliased edges) and the centre's pixel."""
    uv = view.project(centre)
    _, _, r = projected_outline(view, centre, radius_mm)
    width, height = view.size
    x0, y0 = int(uv[0] - r - 4), int(uv[1] - r - 4)
    n = int(2 * r + 8)
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    ys, xs = np.mgrid[:n, :n]
    sx = (x0 + xs)[..., None, None] + sub[None, None, None, :]
    sy = (y0 + ys)[..., None, None] + sub[None, None, :, None]
    sx, sy = np.broadcast_arrays(sx, sy)
    o, d = view.rays(np.stack([sx.ravel(), sy.ravel()], axis=1))
    w = centre - o
    along = (w * d).sum(axis=1)
    inside = ((w * w).sum(axis=1) - along**2 < radius_mm**2).reshape(sx.shape)
    across, down = sx - uv[0], sy - uv[1]  # the finger comes from below (+v)
    covered = (np.abs(across) < 7.0 / 8.0 * r) & (down > 0) & (down**2 > (r - cut_px) ** 2 - across**2)
    share = (inside & ~covered).mean(axis=(2, 3))
    full = np.zeros((height, width))
    full[y0 : y0 + n, x0 : x0 + n] = share
    ball, water = np.array([40.0, 60.0, 220.0]), np.array([118.0, 104.0, 52.0])
    image = np.rint(full[..., None] * ball + (1.0 - full[..., None]) * water).astype(np.uint8)
    return full >= 0.5, image, uv


def test_a_ball_whose_own_finger_covers_its_rim_is_fitted_to_its_centre(pinhole, monkeypatch):
    """A ball 98 % seen, its rim cut 0.9 px inside the circle over its finger's width: the last fit's
    band is narrow inside the circle (nothing in front of a ball moves its outline outward), so the
    centre lands within 0.08 px of the truth; with the band as wide inside as outside the cut points
    count and pull it ~0.3 px away from the finger."""
    import vision.ball_refit as ball_refit

    view = pinhole.views["left"]
    centre = np.array([20.0, -15.0, 70.0])
    mask, image, uv = _rim_cut(view, centre, 8.0, 0.9)
    start = centre + np.array([0.0, 0.3, 0.4])
    (fit,) = refit_balls([(view, mask, start)], 8.0, max_shift_mm=1.5, images=[image])
    assert fit is not None and fit.support > 0.9
    assert np.hypot(*(fit.uv - uv)) < 0.08
    monkeypatch.setattr(ball_refit, "ARC_BAND_IN_PX", ball_refit.ARC_BAND_OUT_PX)
    (wide,) = refit_balls([(view, mask, start)], 8.0, max_shift_mm=1.5, images=[image])
    assert wide is not None and wide.uv[1] - uv[1] < -0.15


def test_a_contour_running_onto_another_balls_outline_is_left_to_that_ball(pinhole):
    """Two balls of one mask 9 mm apart (their blobs merged: the contour runs from one ball's outline onto
    the other's): each fit keeps the points on its own outline and leaves the other's to it, the points
    near both (the junction) to the nearer one."""
    from vision.ball_refit import OWNED_PX, _owned, _predicted

    view = pinhole.views["left"]
    lower, upper = np.array([20.0, -15.0, 70.0]), np.array([20.0, -15.0, 79.0])
    mask = np.zeros(view.size[::-1], bool)
    requests = [(view, mask, lower), (view, mask, upper)]
    pred = _predicted(requests, 8.0, 1.0)
    a = np.linspace(0.0, 2.0 * np.pi, 90, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    # the merged blob's contour in each ball's round frame: the union's outline (each circle outside the other)
    circles = [pred.seed[k] + (pred.rho[k] - 0.5) * ring for k in range(2)]
    outline = np.concatenate(
        [circles[0][np.hypot(*(circles[0] - pred.seed[1]).T) > pred.rho[1] - 0.5],
         circles[1][np.hypot(*(circles[1] - pred.seed[0]).T) > pred.rho[0] - 0.5]]
    )  # fmt: skip
    pts = [outline.copy(), outline.copy()]
    moved = [np.ones(len(outline), bool)] * 2
    kept, _ = _owned(requests, np.array([0, 1]), pts, moved, pred, np.array([True, True]))
    for k in range(2):
        own = np.abs(np.hypot(*(kept[k] - pred.seed[k]).T) - (pred.rho[k] - 0.5))
        other = np.abs(np.hypot(*(kept[k] - pred.seed[1 - k]).T) - (pred.rho[1 - k] - 0.5))
        assert np.all(own < 1e-6)  # none of the other ball's outline left
        assert np.all((other >= OWNED_PX) | (own <= other))
        assert len(kept[k]) < len(outline) - 20
    # a ball alone in its mask keeps every point
    alone, _ = _owned(requests[:1], np.array([0]), pts[:1], moved[:1], pred, np.array([True]))
    assert len(alone[0]) == len(outline)


def test_the_simulated_camera_draws_each_ball_where_its_rays_meet_it(pinhole):
    """The ray-cast camera's label of a whole ball is the ball's exact silhouette (rays within its radius
    of its centre) but for a few anti-aliased edge pixels, in every view."""
    model = HandModel()
    renderer = Renderer(pinhole, model, Realism.none(), seed=0)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(2):
        truth = renderer.render(model.random_config(rng), labels=True)
        for name, view in pinhole.views.items():
            for i in np.flatnonzero(truth.tips_share[name] > 0.999).tolist():
                exact = _silhouette(view, truth.pose.tips[i], pinhole.marker_radius_mm)
                drawn = truth.labels[name] == LABEL_MARKER + i
                assert (exact ^ drawn).sum() <= 0.01 * exact.sum() + 2
                checked += 1
    assert checked >= 5


def test_directions_near_a_tip_are_the_fingers_own_at_that_place():
    model = HandModel()
    prior = TipPrior(model)
    cfg_dirs = model.forward(model.random_config(np.random.default_rng(1)))
    tip = cfg_dirs.tips[0]
    dirs = prior.directions_near("F1", tip, 3.0)
    assert len(dirs) > 0
    assert np.linalg.norm(dirs, axis=1) == pytest.approx(np.ones(len(dirs)))
    # the true direction is among them, to the grid's step
    assert float((dirs @ cfg_dirs.tip_directions[0]).max()) > np.cos(np.radians(8.0))
    assert len(prior.directions_near("F1", tip + 500.0, 3.0)) == 0
