"""The pinhole view through a flat tank wall (vision.refraction): its projection and back-projection agree,
the bent rays obey Snell's law at the wall, the set-up keeps the hand's size, and a ball's outline through the
wall is the projected ring's."""

from __future__ import annotations

import numpy as np
import pytest

from vision.calib import load_calib, pinhole_calib_path
from vision.outline import outline_shapes
from vision.refraction import FlatWall, RefractedView, through_wall


@pytest.fixture(scope="module")
def dry():
    return load_calib(pinhole_calib_path())


def _points(n: int = 300) -> np.ndarray:
    return np.random.default_rng(0).normal(0.0, 40.0, (n, 3)) + np.array([0.0, 0.0, 55.0])


@pytest.mark.parametrize("tilt", [0.0, 12.0])
def test_every_point_lies_on_the_ray_of_its_own_pixel(dry, tilt):
    for view in dry.views.values():
        wet = RefractedView.through(view, FlatWall(150.0, tilt))
        p = _points()
        o, d = wet.rays(wet.project(p))
        w = p - o
        miss = np.linalg.norm(w - (w * d).sum(axis=1, keepdims=True) * d, axis=1)
        assert miss.max() < 1e-4, view.name
        assert ((w * d).sum(axis=1) > 0).all()  # ahead of the wall, not behind it


def test_the_rays_bend_at_the_wall_by_snells_law(dry):
    view = next(iter(dry.views.values()))
    wall = FlatWall(150.0, 8.0)
    wet = RefractedView.through(view, wall)
    uv = np.random.default_rng(1).uniform(20, 400, (50, 2))
    _, d_air = view.rays(uv)
    o, d_water = wet.rays(uv)
    n = view.rotation.T @ wall.normal  # the wall's normal in the hand frame
    sin_air = np.linalg.norm(np.cross(d_air, n), axis=1)
    sin_water = np.linalg.norm(np.cross(d_water, n), axis=1)
    assert np.allclose(sin_air, wall.index * sin_water, atol=1e-9)
    # each ray enters the water on the wall's plane
    assert np.allclose(view.to_camera(o) @ wall.normal, wall.distance_mm)


def test_a_point_before_the_wall_projects_straight(dry):
    view = next(iter(dry.views.values()))
    wet = RefractedView.through(view, FlatWall(400.0))
    near = view.center + 100.0 * view.look + [[0.0, 0.0, 0.0], [5.0, -3.0, 2.0]]
    assert np.allclose(wet.project(near), view.project(near))


def test_set_up_behind_the_wall_keeps_the_hand_s_size(dry):
    wet = through_wall(dry, FlatWall())
    centre = np.array([0.0, 0.0, 55.0])
    for name, view in dry.views.items():
        ratio = float(wet.views[name].mm_per_px_at(centre) / view.mm_per_px_at(centre))
        # paraxially exact; these views are 15–25° off the camera's axis, where the wall shrinks them by 1–4 %
        assert abs(ratio - 1.0) < 0.05, name


def test_the_outline_through_the_wall_is_the_projected_ring(dry):
    wet = through_wall(dry, FlatWall())
    view = wet.views["left"]
    p = np.array([[10.0, -20.0, 90.0]])
    off, shape, rho = outline_shapes(view, p, np.array([8.0]))
    # many points of the ring across the ray, mapped round by the shape: all at ρ from the outline's centre
    a, b = view._across(p)
    t = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    ring = p + 8.0 * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)
    c = view.project(p)[0] + off[0]
    r = np.linalg.norm((view.project(ring) - c) @ shape[0].T, axis=1)
    assert np.allclose(r, rho[0], rtol=0.01)
    assert 0.8 < rho[0] * view.mm_per_px_at(p)[0] / 8.0 < 1.2


def test_a_wall_that_cannot_be_is_refused():
    for bad in ({"distance_mm": -1.0}, {"index": 0.5}, {"tilt_deg": 80.0}):
        with pytest.raises(ValueError):
            FlatWall(**bad)
