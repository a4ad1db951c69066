"""A pinhole view through a flat tank wall: the rays bent at the wall by Snell's law (the simulated camera's
``--refraction``).

The camera sits in air and the hand in water behind a flat wall. A view's virtual camera behind its mirror
sees the mirror image of the wall at the same distance along the light path as the real camera sees the wall
itself, so one description serves every view: the wall's plane in the view's camera frame, ``distance_mm``
from the camera centre along its unit normal (by default the optical axis: a camera square to the wall;
``tilt_deg`` turns the normal about the camera's x axis), and the water's refractive index relative to air.
The wall is thin (its glass shifts a ray sideways by a fraction of its thickness: left out).

:class:`RefractedView` is a :class:`~vision.camera_model.PinholeView` whose :meth:`~RefractedView.rays` are
bent at the wall (each starts at the point where it enters the water) and whose
:meth:`~RefractedView.project` finds, per hand point, the point of the wall its light crosses (Snell's law in
the plane of the wall's normal through the camera centre and the point: one unknown, solved by bisection and
Newton). A point between the camera and the wall projects straight. Only the simulated camera draws through
it (its rays, projections, distances and outlines all come from the view); a reconstruction uses a plain
pinhole calibration, the one `softhand calibrate` fits through the wall (what the pinhole model absorbs of
the refraction, and what it cannot: the rays through a flat interface do not meet in one point). Not for
reconstruction: the transmit stage's compiled loops (:mod:`vision.refit_kernels`) take a pinhole view's R,
t, K and distortion, and would see this view without its wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from vision.calib import Calibration
from vision.camera_model import PinholeView

#: water's refractive index relative to air (20 °C, visible light)
WATER_INDEX = 1.333
#: points of the ring around a ball projected to measure its outline (:meth:`RefractedView.outline_shapes`)
RING_POINTS = 8
_RING = np.linspace(0.0, 2.0 * np.pi, RING_POINTS, endpoint=False)


@dataclass(frozen=True)
class FlatWall:
    """The tank wall as a view's camera sees it: ``distance_mm`` from the camera centre along its normal,
    the normal tilted by ``tilt_deg`` from the optical axis about the camera's x axis, the water behind it of
    refractive index ``index`` (relative to the air in front)."""

    distance_mm: float = 150.0
    tilt_deg: float = 0.0
    index: float = WATER_INDEX

    def __post_init__(self) -> None:
        if not (self.distance_mm > 0 and math.isfinite(self.distance_mm)):
            raise ValueError(f"wall distance {self.distance_mm} mm: must be a positive distance")
        if not (1.0 <= self.index < 3.0):
            raise ValueError(f"refractive index {self.index}: must be in [1, 3)")
        if not abs(self.tilt_deg) < 60.0:
            raise ValueError(f"wall tilt {self.tilt_deg}°: must be within ±60° of the optical axis")

    @cached_property
    def normal(self) -> np.ndarray:
        """The wall's unit normal (3,) in the camera frame, away from the camera."""
        a = math.radians(self.tilt_deg)
        return np.array([0.0, -math.sin(a), math.cos(a)])


@dataclass(frozen=True)
class RefractedView(PinholeView):
    """A pinhole view whose light crosses :attr:`wall` (see the module docstring). Same fields as
    :class:`~vision.camera_model.PinholeView` plus ``wall``; ``model`` stays "pinhole" (the same camera, the
    same image)."""

    wall: FlatWall = FlatWall()

    @classmethod
    def through(cls, view: PinholeView, wall: FlatWall) -> RefractedView:
        """``view`` seen through ``wall``."""
        return cls(view.name, view.region, view.flip, view.camera, view.rvec, view.tvec, wall)

    @classmethod
    def set_up(cls, view: PinholeView, wall: FlatWall, centre_mm=(0.0, 0.0, 55.0)) -> RefractedView:
        """``view``'s camera set up again behind ``wall`` as a lab would: moved back along its optical axis
        until the hand at ``centre_mm`` shows at the size it had without the wall. Near the axis a flat
        interface shows a point at depth z (z > d) as if it were at d + (z − d) / n, so the camera moves back
        by (n − 1)(z_c − d), z_c the centre's depth; away from the axis and the centre's depth the views
        differ from the plain pinhole's: what a calibration through the wall has to take up."""
        z_c = float(view.depth(np.asarray(centre_mm, float)))
        back = (wall.index - 1.0) * max(z_c - wall.distance_mm, 0.0)
        tvec = (view.tvec[0], view.tvec[1], view.tvec[2] + back)
        return cls(view.name, view.region, view.flip, view.camera, view.rvec, tvec, wall)

    # -- hand frame ↔ camera frame -------------------------------------------------------------------
    def _to_hand(self, cam: np.ndarray) -> np.ndarray:
        return (cam - self.translation) @ self.rotation

    def entry_points(self, points: np.ndarray) -> np.ndarray:
        """Where the light from hand points (N, 3) mm crosses the wall (N, 3), hand frame (the point
        itself where it lies in front of the wall; NaN behind the camera)."""
        cam = self.to_camera(np.asarray(points, float).reshape(-1, 3))
        n, d = self.wall.normal, self.wall.distance_mm
        z = cam @ n  # along the normal
        radial = cam - z[:, None] * n
        r = np.linalg.norm(radial, axis=1)
        e = radial / np.maximum(r, 1e-300)[:, None]
        x = _entry_radius(r, np.maximum(z - d, 0.0), d, self.wall.index)
        q = d * n + x[:, None] * e
        q = np.where((z > d)[:, None], q, cam)  # in front of the wall: straight to the camera
        q[z <= 0] = np.nan
        return self._to_hand(q)

    # -- the camera model --------------------------------------------------------------------------------
    def project(self, points: np.ndarray) -> np.ndarray:
        """Flipped-view pixels (..., 2) of hand points (..., 3) mm: the pinhole projection of the point where
        each one's light crosses the wall."""
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 3)
        if flat.shape[0] == 0:
            return np.zeros((*p.shape[:-1], 2))
        q = self.entry_points(flat)
        uv = np.full((len(flat), 2), np.nan)
        ok = np.isfinite(q).all(axis=1)
        if ok.any():
            uv[ok] = super().project(q[ok])
        return uv.reshape((*p.shape[:-1], 2))

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-projection of flipped-view pixels (N, 2): each ray's point where it enters the water (N, 3)
        and its unit direction in the water (N, 3), hand frame (a ray that never reaches the wall: the camera
        centre and its direction in air)."""
        o, d_hand = super().rays(uv)
        v = d_hand @ self.rotation.T  # camera frame
        n, dist = self.wall.normal, self.wall.distance_mm
        cos_i = v @ n
        hits = cos_i > 1e-9
        s = np.where(hits, dist / np.where(hits, cos_i, 1.0), 0.0)
        eta = 1.0 / self.wall.index
        cos_t = np.sqrt(np.maximum(1.0 - eta * eta * (1.0 - cos_i * cos_i), 0.0))
        t = eta * v - (eta * cos_i - cos_t)[:, None] * n
        t = np.where(hits[:, None], t, v)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        q = self._to_hand(s[:, None] * v)
        return np.where(hits[:, None], q, o), t @ self.rotation

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (...,) mm along each point's ray from where it enters the water (what hides what along
        a ray of :meth:`rays`)."""
        p = np.asarray(points, dtype=float)
        q = self.entry_points(p.reshape(-1, 3))
        return np.linalg.norm(p.reshape(-1, 3) - q, axis=1).reshape(p.shape[:-1])

    def _across(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Two unit vectors (N, 3) across each point's ray in the water, hand frame."""
        p = np.asarray(points, float).reshape(-1, 3)
        w = p - self.entry_points(p)
        w /= np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
        helper = np.where((np.abs(w[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        a = np.cross(w, helper)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        return a, np.cross(w, a)

    def mm_per_px_at(self, points: np.ndarray) -> np.ndarray:
        """The local scale (...,) mm per pixel at hand points (..., 3): a millimetre across the point's ray
        each way, projected, averaged."""
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 3)
        a, b = self._across(flat)
        px = [np.linalg.norm(self.project(flat + e) - self.project(flat - e), axis=1) / 2.0 for e in (a, b)]
        return (2.0 / (px[0] + px[1])).reshape(p.shape[:-1])

    def outline_shapes(self, centres: np.ndarray, radius_mm: np.ndarray) -> tuple[np.ndarray, ...]:
        """The outlines of balls (:func:`vision.outline.outline_shapes`' terms: offsets (N, 2) px, symmetric
        maps (N, 2, 2) that make them round, round radii ρ (N,) px) through the wall: the ring of each
        ball across its ray in the water, projected at :data:`RING_POINTS` points. (The tangent circle from
        the rays' virtual meeting point is smaller by a factor √(1 − r²/D²) and nearer by r²/D, D the
        distance: 10⁻⁴ of the radius and a tenth of a mm along the ray at the rig's 600 mm.)"""
        p = np.asarray(centres, float).reshape(-1, 3)
        r = np.broadcast_to(np.asarray(radius_mm, float), (len(p),))
        a, b = self._across(p)
        ring = p[:, None] + r[:, None, None] * (
            np.cos(_RING)[None, :, None] * a[:, None] + np.sin(_RING)[None, :, None] * b[:, None]
        )
        uv = self.project(ring)  # (N, M, 2)
        mu = uv.mean(axis=1)
        c = uv - mu[:, None]
        s = 2.0 * np.einsum("nmi,nmj->nij", c, c) / RING_POINTS  # the outline's A Aᵀ
        root = np.sqrt(np.maximum(s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] ** 2, 1e-12))
        rho = np.sqrt(root)
        # the map ρ S^(−½): S^½ = (S + √det I) / √(tr S + 2 √det)
        half = (s + root[:, None, None] * np.eye(2)) / np.sqrt(s[:, 0, 0] + s[:, 1, 1] + 2.0 * root)[
            :, None, None
        ]
        shape = rho[:, None, None] * np.linalg.inv(half)
        bad = ~(np.isfinite(shape).all(axis=(1, 2)) & np.isfinite(rho))
        shape[bad], rho = np.eye(2), np.where(bad, np.nan, rho)
        return mu - self.project(p), shape, rho


def through_wall(calib: Calibration, wall: FlatWall, centre_mm=(0.0, 0.0, 55.0)) -> Calibration:
    """``calib`` with every pinhole view set up behind ``wall`` (:meth:`RefractedView.set_up`); an
    orthographic view is left as it is (it has no camera centre to put behind a wall)."""
    views = {
        n: RefractedView.set_up(v, wall, centre_mm) if isinstance(v, PinholeView) else v
        for n, v in calib.views.items()
    }
    return replace(calib, views=views, source=f"{calib.source} through a {wall.distance_mm:g} mm wall")


def _entry_radius(r: np.ndarray, depth_mm: np.ndarray, d: float, index: float) -> np.ndarray:
    """The distance (N,) mm from the wall's foot (the normal through the camera centre) to where the light
    of a point ``r`` (N,) mm off that normal and ``depth_mm`` (N,) behind the wall crosses it, ``d`` mm from
    the camera: the root of sin(air) = index · sin(water), monotonic in [0, r]. Bisection to a bracket of
    r / 2⁶, then Newton steps kept inside it (quadratic convergence to 1e-9 mm)."""
    lo, hi = np.zeros_like(r), r.copy()

    def f(x):
        return x / np.hypot(x, d) - index * (r - x) / np.maximum(np.hypot(r - x, depth_mm), 1e-12)

    for _ in range(6):
        mid = 0.5 * (lo + hi)
        neg = f(mid) < 0.0
        lo, hi = np.where(neg, mid, lo), np.where(neg, hi, mid)
    x = 0.5 * (lo + hi)
    for _ in range(6):
        g = np.hypot(r - x, depth_mm)
        df = d * d / np.hypot(x, d) ** 3 + index * depth_mm**2 / np.maximum(g, 1e-9) ** 3
        x = np.clip(x - f(x) / np.maximum(df, 1e-300), lo, hi)
    return x


__all__ = ["WATER_INDEX", "FlatWall", "RefractedView", "through_wall"]
