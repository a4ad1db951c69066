"""A renderer of the one-camera-seven-mirror composite frame, from a hand pose and any calib.toml.

Every view of the :class:`~vision.calib.Calibration` is drawn as an orthographic projection of the hand
(finger bodies as shaded tubes along the centrelines, orange fingertip balls, the palm, optionally a
translucent bottle with an opaque label), painted far to near along the view's viewing direction, then
mirrored into its region of the composite frame. Realism (:class:`Realism`: sensor noise, blur, lighting
and colour shifts per mirror path, turbidity, bubbles) is applied on top. Drawing uses OpenCV primitives
with sub-pixel coordinates (``shift``); what does not change between frames (background, per-view
mappings, colours) is prepared once per renderer, and a tube's silhouette takes only the disks it needs
(:func:`_tube_shape`), so a 1280×960 frame renders well inside a 30 fps camera's 33 ms on one core.

The result carries the ground truth: the configuration and pose, the fingertip pixels per view (composite
frame), whether each tip ball is visible, and (on request) a label image per view from which finger masks
are read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from kinematics.model import HandConfig, HandModel, HandPose
from kinematics.names import FINGERS
from vision.calib import Calibration, ViewCalib
from vision.framecode import draw_frame_code

_SHIFT = 4
_ONE = 1 << _SHIFT

#: Label values in the per-view label images of :class:`RenderResult`.
LABEL_BACKGROUND = 0
LABEL_FINGER = 1  # + finger index (1..6): finger body
LABEL_MARKER = 11  # + finger index (11..16): fingertip ball
LABEL_PALM = 20
LABEL_BOTTLE = 21
LABEL_BOTTLE_LABEL = 22

_WATER_BGR = np.array([118.0, 104.0, 52.0])  # blue-green tank water
_RIG_BGR = (38, 38, 40)


@dataclass(frozen=True)
class Realism:
    """Camera and tank effects. Units: grey levels (0..255) for noise and shifts, pixels for blur."""

    noise_sigma: float = 2.5
    blur_sigma: float = 0.6
    lighting: float = 0.06  # ± relative gain per view and colour channel
    colour_shift: float = 5.0  # ± offset per view and channel, grey levels
    turbidity: float = 0.0  # 0..1: haze toward the water colour
    bubbles: int = 0  # bubbles per frame

    @classmethod
    def none(cls) -> Realism:
        """A perfect drawing: no noise, blur or lighting variation."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0)

    @classmethod
    def noisy(cls) -> Realism:
        """A murky tank: strong noise, more blur, lighting swings, turbidity and bubbles."""
        return cls(
            noise_sigma=7.0, blur_sigma=1.0, lighting=0.15, colour_shift=12.0, turbidity=0.25, bubbles=20
        )


@dataclass(frozen=True)
class Bottle:
    """A standing bottle (the paper's grasped object): a vertical cylinder, mm in the hand frame.

    Its wall is translucent (``alpha``), its label band ``label_z_mm`` (z0, z1) opaque.
    """

    centre_mm: tuple[float, float] = (62.0, 0.0)
    radius_mm: float = 24.0
    z_range_mm: tuple[float, float] = (20.0, 210.0)
    label_z_mm: tuple[float, float] = (95.0, 125.0)
    alpha: float = 0.35

    @classmethod
    def random(cls, rng: np.random.Generator) -> Bottle:
        z0 = float(rng.uniform(80.0, 140.0))
        return cls(
            centre_mm=(float(rng.uniform(55.0, 75.0)), float(rng.uniform(-20.0, 20.0))),
            radius_mm=float(rng.uniform(20.0, 28.0)),
            label_z_mm=(z0, z0 + float(rng.uniform(15.0, 30.0))),
        )


@dataclass
class RenderResult:
    """A rendered composite frame and its ground truth.

    ``image`` (H, W, 3) uint8 BGR; ``tips_px[view]`` (6, 2) the fingertip centres in composite pixels;
    ``tips_visible[view]`` (6,) bool, the tip ball at least half visible, and ``labels[view]`` (h, w) uint8
    in flipped-view pixels (see ``LABEL_*``): both only when rendered with ``labels=True``.
    """

    image: np.ndarray
    config: HandConfig
    pose: HandPose
    tips_px: dict[str, np.ndarray]
    tips_visible: dict[str, np.ndarray]
    labels: dict[str, np.ndarray] = field(default_factory=dict)
    bottle: Bottle | None = None

    def finger_mask(self, view: str, finger: str) -> np.ndarray:
        """The visible pixels (h, w) bool of one finger (body and ball) in a view, flipped-view pixels."""
        i = FINGERS.index(finger)
        lab = self.labels[view]
        return (lab == LABEL_FINGER + i) | (lab == LABEL_MARKER + i)


def _fill_tube(img: np.ndarray, xy: np.ndarray, r: float, colour: Any, line: int) -> None:
    """Fill the silhouette of a tube of radius ``r`` px along points ``xy`` (n, 2), sub-pixel exact.

    The outline polygon plus a disk at every point: what label images are drawn with (``LINE_8``),
    so that their pixels do not depend on the shortcuts :func:`_tube_shape` takes for the picture.
    """
    d = np.gradient(xy, axis=0) if len(xy) > 1 else np.array([[0.0, 1.0]])
    norm = np.hypot(d[:, 0], d[:, 1])
    good = norm > 1e-6
    ri = round(r * _ONE)
    if good.sum() >= 2:
        n = np.stack([-d[good, 1], d[good, 0]], -1) / norm[good, None]
        c = xy[good]
        poly = np.vstack([c + r * n, (c - r * n)[::-1]])
        cv2.fillPoly(img, [np.round(poly * _ONE).astype(np.int32)], colour, line, _SHIFT)
    for q in np.round(xy * _ONE).astype(np.int32):
        cv2.circle(img, (int(q[0]), int(q[1])), ri, colour, -1, line, _SHIFT)


_Shape = tuple[np.ndarray | None, np.ndarray, np.ndarray]

#: A disk left out of a tube's silhouette may stick out of the outline polygon by at most this (px).
_DISK_TOLERANCE_PX = 0.05
#: Above this total turning (rad) of a projected centreline its outline may overlap itself (a hairpin,
#: a fold where the bending plane is seen edge on); fillPoly's even-odd rule would leave holes there.
_MAX_TURN_RAD = np.radians(150.0)
#: How much wider (px) the outline is drawn when disks are left out. A disk at every centreline point,
#: each with its own anti-aliased edge touching the outline's (OpenCV's coverage counted twice there),
#: made the rim 0.14 px wider on average than the outline alone: the summed coverage per pixel of
#: perimeter over the tubes of random poses in the simulated rig's views. Widening the outline by as
#: much keeps the rim where the colour detector and the learned models have seen it.
_RIM_WIDENING_PX = 0.14


def _tube_shape(xy: np.ndarray, r: float) -> _Shape:
    """The silhouette of a tube of radius ``r`` px along points ``xy`` (n, 2), as OpenCV draws it.

    Returns the outline polygon (m, 2) (or None), the centres (k, 2) of the disks it needs and the
    points (n, 2), all fixed point (``_SHIFT``) int32. The silhouette is the outline (the centreline
    offset by ±r along its normals) plus disks: at the ends (the caps), and where the outline alone
    falls short: a sharp turn between neighbouring normals, where a disk sticks out of the polygon's
    chord by about r·Δ²/8 (kept when that exceeds ``_DISK_TOLERANCE_PX``), a curvature radius below
    1.5 r, where the inner offset folds, or a turning so large that the outline may overlap itself
    (every disk then, as the labels have). Elsewhere a disk lies inside the polygon (to well under
    0.1 px): drawing one there anyway (about 900 per frame) used to be most of the renderer's time.
    Where disks are left out the outline is widened by ``_RIM_WIDENING_PX`` to make up for what their
    anti-aliased edges added.
    """
    if len(xy) < 2:
        q = np.round(xy * _ONE).astype(np.int32)
        return None, q, q
    return _tube_shapes(xy[None], np.array([float(r)]))[0]


def _tube_shapes(xy: np.ndarray, r: np.ndarray) -> list[_Shape]:
    """:func:`_tube_shape` of k tubes at once: points ``xy`` (k, n, 2) with n ≥ 2, radii ``r`` (k,) px.

    Vectorised over tubes (numpy's cost is per call: a frame draws some eighty tubes); a tube with
    coincident neighbouring points (seen end on) goes through :func:`_masked_tube_shape`.
    """
    q = np.round(xy * _ONE).astype(np.int32)
    d = np.empty_like(xy)
    d[:, 1:-1] = 0.5 * (xy[:, 2:] - xy[:, :-2])  # np.gradient's central differences, one-sided at the ends
    d[:, 0] = xy[:, 1] - xy[:, 0]
    d[:, -1] = xy[:, -1] - xy[:, -2]
    norm = np.hypot(d[..., 0], d[..., 1])  # (k, n)
    good = (norm > 1e-6).all(axis=1)
    t = d / np.where(norm > 1e-6, norm, 1.0)[..., None]  # unit tangents
    ang = np.arccos(np.clip(np.einsum("knj,knj->kn", t[:, 1:], t[:, :-1]), -1.0, 1.0))  # (k, n - 1) rad
    step = np.diff(xy, axis=1)
    seg = np.hypot(step[..., 0], step[..., 1])
    sharp = (ang > np.sqrt(8.0 * _DISK_TOLERANCE_PX / r)[:, None]) | (seg < 1.5 * r[:, None] * ang)
    keep = np.zeros(q.shape[:2], bool)
    keep[:, [0, -1]] = True
    keep[:, :-1] |= sharp
    keep[:, 1:] |= sharp
    keep[ang.sum(axis=1) > _MAX_TURN_RAD] = True
    r_out = r + _RIM_WIDENING_PX * ~keep.all(axis=1)
    off = r_out[:, None, None] * np.stack([-t[..., 1], t[..., 0]], -1)
    poly_q = np.round(np.concatenate([xy + off, (xy - off)[:, ::-1]], axis=1) * _ONE).astype(np.int32)
    return [
        (poly_q[i], q[i][keep[i]], q[i]) if good[i] else _masked_tube_shape(xy[i], float(r[i]))
        for i in range(len(xy))
    ]


def _masked_tube_shape(xy: np.ndarray, r: float) -> _Shape:
    """:func:`_tube_shape` of a tube with coincident neighbouring points: the outline of the others, and
    every disk (such a tube is seen end on, or nearly: short and rare)."""
    q = np.round(xy * _ONE).astype(np.int32)
    d = np.gradient(xy, axis=0)
    norm = np.hypot(d[:, 0], d[:, 1])
    good = norm > 1e-6
    if good.sum() < 2:
        return None, q, q
    n = np.stack([-d[good, 1], d[good, 0]], -1) / norm[good, None]
    c = xy[good]
    poly = np.vstack([c + r * n, (c - r * n)[::-1]])
    return np.round(poly * _ONE).astype(np.int32), q, q


class _ViewMap:
    """How one view's flipped-view pixels (u, v) land on its canvas (its region of the composite frame):
    ``x = sx·u + bx``, ``y = sy·v + by`` (the mirror applied again), precomputed per renderer."""

    def __init__(self, view: ViewCalib) -> None:
        _, _, w, h = view.region
        hor = view.flip in ("horizontal", "both")
        ver = view.flip in ("vertical", "both")
        self.scale = np.array([-1.0 if hor else 1.0, -1.0 if ver else 1.0])
        self.shift = np.array([w - 1.0 if hor else 0.0, h - 1.0 if ver else 0.0])

    def canvas(self, uv: np.ndarray) -> np.ndarray:
        """Canvas pixels (..., 2) of flipped-view pixels (..., 2)."""
        return uv * self.scale + self.shift


@dataclass(frozen=True)
class _ViewTubes:
    """One view's share of :meth:`Renderer._tubes`: centrelines (6, n, 2) and (3, n, 2) in view pixels,
    and the outlines of the fingers' collars and bodies and of the palm actuators."""

    fingers_uv: np.ndarray
    palm_uv: np.ndarray
    collars: list[_Shape]
    bodies: list[_Shape]
    palms: list[_Shape]


class _Paint:
    """The three BGR tones of a shaded tube of one colour: dark rim, body, lit core."""

    def __init__(self, colour: np.ndarray) -> None:
        self.rim = tuple(float(min(255.0, c * 0.62)) for c in colour)
        self.body = tuple(float(min(255.0, c * 0.85)) for c in colour)
        self.core = tuple(float(min(255.0, c * 1.05)) for c in colour)


class Renderer:
    """Draws composite frames for one calibration and hand model. ``seed`` drives the realism."""

    def __init__(
        self,
        calib: Calibration,
        model: HandModel | None = None,
        realism: Realism | None = None,
        seed: int = 0,
        samples: int = 16,
    ) -> None:
        self.calib = calib
        self.model = model or HandModel()
        self.realism = realism if realism is not None else Realism()
        self.rng = np.random.default_rng(seed)
        self.samples = samples
        self._background = self._make_background()
        self._noise_bank: np.ndarray | None = None
        self._noise_sigma = 0.0
        fr = self.calib.fingertip_rgb
        self._orange = np.array([fr[2], fr[1], fr[0]], dtype=float)
        br = self.calib.body_rgb
        self._body = np.array([br[2], br[1], br[0]], dtype=float)
        # everything per view or per colour that does not change from frame to frame
        self._maps = {name: _ViewMap(view) for name, view in calib.views.items()}
        self._paint_body = _Paint(self._body)
        self._paint_collar = _Paint(np.array([60.0, 60.0, 66.0]))
        self._paint_palm = _Paint(self._body * 0.85)
        o = self._orange
        self._ball_tones = (
            tuple(float(v) * 0.78 for v in o),
            tuple(float(v) for v in o),
            tuple(float(v) for v in np.minimum(255.0, o * 1.0 + np.array([60.0, 50.0, 0.0]))),
        )
        self._palm_tone = tuple(float(c) * 0.7 for c in self._body)
        self._finger_radii = np.array([g.radius_mm for g in self.model.geometry.fingers])  # (6,) mm

    # -- public ---------------------------------------------------------------------------------

    def render(
        self,
        config: HandConfig,
        bottle: Bottle | None = None,
        frame_index: int | None = None,
        labels: bool = False,
        realism: Realism | None = None,
    ) -> RenderResult:
        """Render one configuration. ``frame_index`` is written into the frame-code strip when given."""
        pose = self.model.forward(config, self.samples)
        img = self._background.copy()
        real = realism if realism is not None else self.realism
        tips_px: dict[str, np.ndarray] = {}
        visible: dict[str, np.ndarray] = {}
        label_images: dict[str, np.ndarray] = {}
        tubes = self._tubes(pose)
        for name, view in self.calib.views.items():
            x, y, w, h = view.region
            # draw straight into the mirrored region (points mirrored), labels in flipped-view pixels
            canvas = img[y : y + h, x : x + w]
            lab = np.zeros((h, w), np.uint8) if labels else None
            self._map = self._maps[name]
            self._draw_view(canvas, lab, view, pose, bottle, tubes[name])
            uv = view.project(pose.tips)
            tips_px[name] = view.to_composite(uv)
            if lab is not None:
                visible[name] = self._tip_visibility(lab, uv, view)
                label_images[name] = lab
        img = self._apply_realism(img, real)
        if frame_index is not None and self.calib.frame_code is not None:
            draw_frame_code(img, self.calib.frame_code, frame_index)
        return RenderResult(img, config, pose, tips_px, visible, label_images, bottle)

    # -- drawing --------------------------------------------------------------------------------

    def _make_background(self) -> np.ndarray:
        c = self.calib
        img = np.full((c.height, c.width, 3), _RIG_BGR, np.uint8)
        rng = np.random.default_rng(12345)
        for view in c.views.values():
            x, y, w, h = view.region
            # water darker with depth, faint tiles of the tank wall behind
            rows = np.linspace(1.08, 0.86, h)[:, None, None]
            tile = np.ones((h, w, 1))
            step = max(8, round(25.0 / view.mm_per_px))
            tile[::step] = 0.93
            tile[:, ::step] = 0.93
            bg = _WATER_BGR[None, None, :] * rows * tile
            bg += rng.normal(0.0, 1.5, (h, w, 1))
            img[y : y + h, x : x + w] = np.clip(bg, 0, 255).astype(np.uint8)
            cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), (70, 70, 74), 2)
        return img

    def _tubes(self, pose: HandPose) -> dict[str, _ViewTubes]:
        """Per view: the pose's centrelines in view pixels, and the outlines of every tube that does not
        depend on the drawing order (collars, finger bodies, palm actuators), worked out for all views
        at once (numpy's cost is per call, not per tube)."""
        views = list(self.calib.views.values())
        fingers_uv = [v.project(pose.centrelines) for v in views]  # (6, n, 2) each
        palm_uv = [v.project(pose.palm_centrelines) for v in views]  # (3, n, 2) each
        fxy = np.stack([self._maps[v.name].canvas(uv) for v, uv in zip(views, fingers_uv, strict=True)])
        pxy = np.stack([self._maps[v.name].canvas(uv) for v, uv in zip(views, palm_uv, strict=True)])
        nv, nf, n, _ = fxy.shape
        npalm = pxy.shape[1]
        mm = np.array([v.mm_per_px for v in views])  # (V,)
        r = self._finger_radii[None, :] / mm[:, None]  # (V, 6) px
        collars = _tube_shapes(fxy[:, :, :2].reshape(nv * nf, 2, 2), (r * 1.15).ravel())
        bodies = _tube_shapes(fxy[:, :, 1:].reshape(nv * nf, n - 1, 2), r.ravel())
        palms = _tube_shapes(pxy.reshape(nv * npalm, -1, 2), np.repeat(10.0 / mm, npalm))
        return {
            v.name: _ViewTubes(
                fingers_uv[k],
                palm_uv[k],
                collars[k * nf : (k + 1) * nf],
                bodies[k * nf : (k + 1) * nf],
                palms[k * npalm : (k + 1) * npalm],
            )
            for k, v in enumerate(views)
        }

    def _draw_view(
        self,
        canvas: np.ndarray,
        lab: np.ndarray | None,
        view: ViewCalib,
        pose: HandPose,
        bottle: Bottle | None,
        tubes: _ViewTubes,
    ) -> None:
        fingers_depth = view.depth(pose.centrelines)  # (6, n) mm
        items: list[tuple[float, str, int]] = []
        for i, d in enumerate(fingers_depth.mean(axis=1)):
            items.append((float(d), "finger", i))
        for j, d in enumerate(view.depth(pose.palm_centrelines).mean(axis=1)):
            items.append((float(d), "palm_act", j))
        items.append((float(view.depth(np.zeros(3))), "palm_body", 0))
        if bottle is not None:
            cx, cy = bottle.centre_mm
            zc = 0.5 * (bottle.z_range_mm[0] + bottle.z_range_mm[1])
            items.append((float(view.depth(np.array([cx, cy, zc]))), "bottle", 0))
        items.sort(key=lambda t: -t[0])  # far first
        r_palm = 10.0 / view.mm_per_px
        for _, kind, i in items:
            if kind == "finger":
                shapes = (tubes.collars[i], tubes.bodies[i])
                self._draw_finger(canvas, lab, view, pose, i, tubes.fingers_uv[i], fingers_depth[i], shapes)
            elif kind == "palm_act":
                palm = tubes.palms[i]
                self._tube(canvas, lab, tubes.palm_uv[i], r_palm, self._paint_palm, LABEL_PALM, palm)
            elif kind == "palm_body":
                self._draw_palm_body(canvas, lab, view)
            elif kind == "bottle" and bottle is not None:
                self._draw_bottle(canvas, lab, view, bottle)

    def _c(self, pts: np.ndarray) -> np.ndarray:
        """Fixed-point canvas coordinates of flipped-view pixels (..., 2) of the view being drawn."""
        return np.round(self._map.canvas(pts) * _ONE).astype(np.int32)

    def _tube(
        self,
        canvas: np.ndarray,
        lab: np.ndarray | None,
        pts: np.ndarray,
        radius_px: float,
        paint: _Paint,
        label: int,
        shape: _Shape | None = None,
    ) -> None:
        """A shaded tube of radius ``radius_px`` along view points (n, 2): dark rim, lit core, highlight.

        The rim, which is the side boundary detectors see, is drawn sub-pixel exact: the silhouette of a
        tube in an orthographic view is the projected centreline widened by the radius, so it is filled
        as that outline polygon plus disks (the caps, and where the projection bends sharply; see
        :func:`_tube_shape`; ``shape`` when already worked out). OpenCV's thick polylines round their
        width to whole pixels.
        """
        if len(pts) == 0:
            return
        poly, disks, p = shape if shape is not None else _tube_shape(self._map.canvas(pts), radius_px)
        if poly is not None:
            cv2.fillPoly(canvas, [poly], paint.rim, cv2.LINE_AA, _SHIFT)
        ri = round(radius_px * _ONE)
        for qx, qy in disks.tolist():
            cv2.circle(canvas, (qx, qy), ri, paint.rim, -1, cv2.LINE_AA, _SHIFT)
        t = max(1, round(2 * radius_px))
        line = p.reshape(-1, 1, 2)
        cv2.polylines(canvas, [line], False, paint.body, max(1, round(t * 0.72)), cv2.LINE_8, _SHIFT)
        cv2.polylines(canvas, [line], False, paint.core, max(1, round(t * 0.34)), cv2.LINE_8, _SHIFT)
        if lab is not None:
            _fill_tube(lab, np.asarray(pts, float), radius_px, label, cv2.LINE_8)

    def _ball(
        self, canvas: np.ndarray, lab: np.ndarray | None, centre: np.ndarray, r: float, label: int
    ) -> None:
        cx, cy = self._c(centre).tolist()
        ri = round(r * _ONE)
        dark, lit, high = self._ball_tones
        cv2.circle(canvas, (cx, cy), ri, dark, -1, cv2.LINE_AA, _SHIFT)
        c2 = (cx - ri // 8, cy - ri // 8)
        cv2.circle(canvas, c2, int(ri * 0.72), lit, -1, cv2.LINE_AA, _SHIFT)
        c3 = (cx - ri // 3, cy - ri // 3)
        cv2.circle(canvas, c3, int(ri * 0.22), high, -1, cv2.LINE_AA, _SHIFT)
        if lab is not None:
            cl = tuple(int(v) for v in np.round(centre * _ONE))
            cv2.circle(lab, cl, ri, label, -1, cv2.LINE_8, _SHIFT)

    def _draw_finger(
        self,
        canvas: np.ndarray,
        lab: np.ndarray | None,
        view: ViewCalib,
        pose: HandPose,
        i: int,
        pts: np.ndarray,
        d: np.ndarray,
        shapes: tuple[_Shape, _Shape],
    ) -> None:
        """Finger ``i`` from its centreline in view pixels ``pts`` (n, 2), depths ``d`` (n,) mm and the
        outlines of its collar and body."""
        r_px = float(self._finger_radii[i]) / view.mm_per_px
        # a dark collar where the finger meets its palm actuator (the fitting), then the body
        self._tube(canvas, lab, pts[:2], r_px * 1.15, self._paint_collar, LABEL_PALM, shapes[0])
        self._tube(canvas, lab, pts[1:], r_px, self._paint_body, LABEL_FINGER + i, shapes[1])
        tip = pose.tips[i]
        self._ball(canvas, lab, pts[-1], self.calib.marker_radius_mm / view.mm_per_px, LABEL_MARKER + i)
        # the part of the body nearer to the camera than the ball covers it
        near = d < view.depth(tip) - self.calib.marker_radius_mm
        if near[:-1].any():
            idx = np.flatnonzero(near)
            lo = max(1, int(idx.min()) - 1)
            self._tube(canvas, lab, pts[lo : int(idx.max()) + 1], r_px, self._paint_body, LABEL_FINGER + i)

    def _draw_palm_body(self, canvas: np.ndarray, lab: np.ndarray | None, view: ViewCalib) -> None:
        b = self.model.geometry.body
        hx, hy = b.thickness_mm / 2, b.width_mm / 2
        corners = np.array(
            [[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, b.height_mm)]
        )
        pts = view.project(corners).astype(np.float32)
        hull = cv2.convexHull(pts).reshape(-1, 2).astype(float)
        cv2.fillConvexPoly(canvas, self._c(hull), self._palm_tone, cv2.LINE_AA, _SHIFT)
        if lab is not None:
            cv2.fillConvexPoly(lab, np.round(hull * _ONE).astype(np.int32), LABEL_PALM, cv2.LINE_8, _SHIFT)

    def _draw_bottle(
        self, canvas: np.ndarray, lab: np.ndarray | None, view: ViewCalib, bottle: Bottle
    ) -> None:
        cx, cy = bottle.centre_mm
        z0, z1 = bottle.z_range_mm
        axis = np.array([0.0, 0.0, 1.0])
        r = bottle.radius_mm
        tint = np.array([150.0, 140.0, 120.0])

        def outline(za: float, zb: float) -> np.ndarray:
            if abs(float(view.look @ axis)) > 0.7:  # seen along its axis: a disk
                ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
                ring = np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang), np.full_like(ang, zb)], -1)
                return view.project(ring)
            side = np.cross(view.look, axis)
            side /= np.linalg.norm(side)
            c0 = np.array([cx, cy, za])
            c1 = np.array([cx, cy, zb])
            quad = np.array([c0 - r * side, c1 - r * side, c1 + r * side, c0 + r * side])
            return view.project(quad)

        poly = outline(z0, z1)
        pts = self._c(poly)
        overlay = canvas.copy()
        cv2.fillPoly(overlay, [pts], tuple(float(c) for c in tint), cv2.LINE_AA, _SHIFT)
        cv2.polylines(overlay, [pts], True, (220.0, 220.0, 210.0), 2, cv2.LINE_AA, _SHIFT)
        cv2.addWeighted(overlay, bottle.alpha, canvas, 1.0 - bottle.alpha, 0.0, dst=canvas)
        if lab is not None:
            cv2.fillPoly(lab, [np.round(poly * _ONE).astype(np.int32)], LABEL_BOTTLE, cv2.LINE_8, _SHIFT)
        if abs(float(view.look @ axis)) <= 0.7:
            band = outline(*bottle.label_z_mm)
            cv2.fillPoly(canvas, [self._c(band)], (170.0, 90.0, 40.0), cv2.LINE_AA, _SHIFT)  # an opaque label
            if lab is not None:
                bl = np.round(band * _ONE).astype(np.int32)
                cv2.fillPoly(lab, [bl], LABEL_BOTTLE_LABEL, cv2.LINE_8, _SHIFT)

    def _tip_visibility(self, lab: np.ndarray | None, uv: np.ndarray, view: ViewCalib) -> np.ndarray:
        out = np.zeros(len(FINGERS), bool)
        if lab is None:
            return out
        h, w = lab.shape
        r = self.calib.marker_radius_mm / view.mm_per_px
        for i, (u, v) in enumerate(uv):
            x0, x1 = int(max(0, np.floor(u - r))), int(min(w, np.ceil(u + r) + 1))
            y0, y1 = int(max(0, np.floor(v - r))), int(min(h, np.ceil(v + r) + 1))
            if x1 <= x0 or y1 <= y0:
                continue
            seen = int(np.count_nonzero(lab[y0:y1, x0:x1] == LABEL_MARKER + i))
            out[i] = seen >= 0.5 * np.pi * r * r
        return out

    # -- realism --------------------------------------------------------------------------------

    def _apply_realism(self, img: np.ndarray, real: Realism) -> np.ndarray:
        rng = self.rng
        if real.bubbles:
            for _ in range(real.bubbles):
                view = list(self.calib.views.values())[int(rng.integers(len(self.calib.views)))]
                x, y, w, h = view.region
                c = (int(x + rng.uniform(0, w)), int(y + rng.uniform(0, h)))
                rad = int(rng.uniform(2, 7))
                cv2.circle(img, c, rad, (235, 235, 225), 1, cv2.LINE_AA)
                cv2.circle(img, (c[0] - rad // 3, c[1] - rad // 3), max(1, rad // 3), (250, 250, 245), -1)
        if real.lighting or real.colour_shift:
            for view in self.calib.views.values():
                x, y, w, h = view.region
                gain = (
                    1.0
                    + rng.uniform(-real.lighting, real.lighting)
                    + rng.uniform(-0.02, 0.02, 3) * (real.lighting > 0)
                )
                off = rng.uniform(-real.colour_shift, real.colour_shift, 3)
                m = np.zeros((3, 4))
                m[:, :3] = np.diag(gain)
                m[:, 3] = off
                roi = img[y : y + h, x : x + w]
                roi[:] = cv2.transform(roi, m)
        if real.turbidity > 0:
            haze = np.empty_like(img)
            haze[:] = _WATER_BGR.astype(np.uint8)
            cv2.addWeighted(img, 1.0 - real.turbidity, haze, real.turbidity, 0.0, dst=img)
        if real.blur_sigma > 0:
            # the kernel cut at 2σ (OpenCV's own choice for uint8 is 3σ): the taps left out weigh under
            # 0.3 % at σ = 0.6 and change no pixel by more than one grey level, for a third less time
            k = 2 * max(1, round(2.0 * real.blur_sigma)) + 1
            img = cv2.GaussianBlur(img, (k, k), real.blur_sigma)
        if real.noise_sigma > 0:
            pos, neg = self._noise(img.shape, real.noise_sigma)
            cv2.add(img, pos, dst=img)
            cv2.subtract(img, neg, dst=img)
        return img

    def _noise(self, shape: tuple[int, ...], sigma: float) -> tuple[np.ndarray, np.ndarray]:
        """Windows of a pre-drawn noise field, split in its positive and negative parts (uint8), so that
        two saturating adds apply it: fresh-looking Gaussian noise per frame at little cost."""
        pad = 64
        h, w, c = shape
        if (
            self._noise_bank is None
            or self._noise_bank.shape[1:3] != (h + pad, w + pad)
            or self._noise_sigma != sigma
        ):
            # from the renderer's own generator (cv2.randn draws from OpenCV's process-wide one), so a
            # seed gives the same frames whatever else ran before
            bank = np.rint(self.rng.standard_normal((h + pad, w + pad, c), dtype=np.float32) * sigma)
            self._noise_bank = np.stack([np.clip(bank, 0, 255), np.clip(-bank, 0, 255)]).astype(np.uint8)
            self._noise_sigma = sigma
        dy, dx = (int(v) for v in self.rng.integers(0, pad, 2))
        win = self._noise_bank[:, dy : dy + h, dx : dx + w]
        return win[0], win[1]
