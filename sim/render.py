"""A renderer of the one-camera-many-mirror composite frame, from a hand pose and any calib.toml.

Every pixel of every view is a ray of the view's own camera model (:func:`pixel_rays`: a pinhole view's ray
through its lens distortion, an orthographic view's parallel ray), and the hand is ray-cast against it
(:mod:`sim.scene`, :mod:`sim.raycast`): the fingertip balls as spheres, the fingers and palm actuators as
chains of capsules along their centrelines with their radii, the palm body as a box, the bottle's label as an
opaque band and its wall as a translucent layer. Each pixel shows what is nearest along its ray, so a finger
covers the lower part of its own ball where it is nearer to the camera (a cap), fingers hide each other in
true depth order, and nothing is drawn that the geometry and calib.toml do not define. Surfaces are lit
(Lambert with ambient light and a highlight, the light fixed in the hand frame); edges are anti-aliased
from the ray's distance to the surface. The view is written into its region of the composite frame with
its mirror flip. Realism (:class:`Realism`: varied lighting, tank background, sensor noise, blur, colour
shifts per mirror path, turbidity, bubbles) is applied on top.

The result carries the ground truth: the configuration and pose, the fingertip pixels per view (composite
frame), how much of each tip ball is seen per view (``tips_share``, ``tips_visible``), and a label image per
view.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from kinematics.model import HandConfig, HandModel, HandPose
from kinematics.names import FINGERS
from sim import raycast
from sim.scene import (
    LABEL_BACKGROUND,
    LABEL_BOTTLE,
    LABEL_BOTTLE_LABEL,
    LABEL_FINGER,
    LABEL_MARKER,
    LABEL_PALM,
    hand_scene,
    materials,
    outlines,
    round_lighting,
    view_rects,
)
from vision.calib import Calibration, View
from vision.framecode import draw_frame_code

_WATER_BGR = np.array([118.0, 104.0, 52.0])  # blue-green tank water
_RIG_BGR = (38, 38, 40)
#: The tank's lamp: direction toward it in the hand frame (above, in front of the grasp side), and the
#: ambient and diffuse gains (ambient high: the tank's walls and water scatter the light all round).
LIGHT_DIR = (0.45, 0.25, 0.86)
LIGHT_AMBIENT = 0.62
LIGHT_DIFFUSE = 0.45
_WALL_TINT = (150.0, 140.0, 120.0)


@dataclass(frozen=True)
class Realism:
    """Camera and tank effects. Units: grey levels (0..255) for noise and shifts, pixels for blur, radians
    for the lamp's wander.

    ``light_jitter``: the lamp's direction varies from frame to frame by about this angle; ``tank``: the tank
    background has caustics (bright ripples of the water's surface) and suspended particles."""

    noise_sigma: float = 2.5
    blur_sigma: float = 0.6
    lighting: float = 0.06  # ± relative gain per view and colour channel
    colour_shift: float = 5.0  # ± offset per view and channel, grey levels
    turbidity: float = 0.0  # 0..1: haze toward the water colour
    bubbles: int = 0  # bubbles per frame
    light_jitter: float = 0.2
    tank: bool = False

    @classmethod
    def none(cls) -> Realism:
        """A perfect drawing: no noise, blur or lighting variation."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, False)

    @classmethod
    def noisy(cls) -> Realism:
        """A murky tank: strong noise, more blur, lighting swings, turbidity, bubbles, caustics."""
        return cls(
            noise_sigma=7.0,
            blur_sigma=1.0,
            lighting=0.15,
            colour_shift=12.0,
            turbidity=0.25,
            bubbles=20,
            light_jitter=0.4,
            tank=True,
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
    ``tips_share[view]`` (6,) float 0..1, the share of each tip ball's own silhouette (the pixels it covers
    with nothing else there) that is seen, ``tips_visible[view]`` (6,) bool, that share ≥ ½; ``labels[view]``
    (h, w) uint8 in flipped-view pixels (see ``LABEL_*``), only when rendered with ``labels=True``.
    """

    image: np.ndarray
    config: HandConfig
    pose: HandPose
    tips_px: dict[str, np.ndarray]
    tips_visible: dict[str, np.ndarray]
    labels: dict[str, np.ndarray] = field(default_factory=dict)
    bottle: Bottle | None = None
    tips_share: dict[str, np.ndarray] = field(default_factory=dict)

    def finger_mask(self, view: str, finger: str) -> np.ndarray:
        """The visible pixels (h, w) bool of one finger (body and ball) in a view, flipped-view pixels."""
        i = FINGERS.index(finger)
        lab = self.labels[view]
        return (lab == LABEL_FINGER + i) | (lab == LABEL_MARKER + i)


@lru_cache(maxsize=32)
def pixel_rays(view: View) -> tuple[np.ndarray, np.ndarray]:
    """A point (h·w, 3) and unit direction (h·w, 3) of the ray of every pixel centre of a view, row by row
    (flipped-view pixels; hand frame, mm), kept per view: undoing the lens distortion of every pixel
    costs far more than a frame."""
    w, h = view.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    ro, rd = view.rays(np.stack([u.ravel(), v.ravel()], axis=1))
    return np.ascontiguousarray(ro), np.ascontiguousarray(rd)


class _ViewBuffers:
    """One view's per-pixel buffers of :func:`sim.raycast.cast_view`, kept between frames."""

    def __init__(self, view: View) -> None:
        w, h = view.size
        n = w * h
        self.width = w
        # float32 and int32: half the memory the kernels stream through per pixel (float32 resolves the
        # ray distance, ~600 mm, to 0.1 µm)
        self.tb, self.te, self.tw = (np.empty(n, np.float32) for _ in range(3))
        self.ib, self.ie = np.empty(n, np.int32), np.empty(n, np.int32)
        self.ae = np.empty(n, np.float32)
        # per row the columns [x0, x1) the kernels wrote, for shade_view to read and reset (w, 0: none)
        self.span = np.empty((h, 2), np.int64)
        self.reset()
        self.flip_x = view.flip in ("horizontal", "both")
        self.flip_y = view.flip in ("vertical", "both")
        self.pinhole = view.model == "pinhole"

    def reset(self) -> None:
        self.tb.fill(np.inf)
        self.te.fill(np.inf)
        self.tw.fill(np.inf)
        self.ib.fill(-1)
        self.ie.fill(-1)
        self.span[:, 0] = self.width
        self.span[:, 1] = 0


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
        self._tank_backgrounds: list[np.ndarray] = []
        self._noise_bank: np.ndarray | None = None
        self._noise_sigma = 0.0
        fr, br = self.calib.fingertip_rgb, self.calib.body_rgb
        self._materials = materials(
            np.array([br[2], br[1], br[0]], dtype=float), np.array([fr[2], fr[1], fr[0]], dtype=float)
        )
        self._buffers = {name: _ViewBuffers(view) for name, view in calib.views.items()}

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
        real = realism if realism is not None else self.realism
        img = self._backdrop(real)
        scene = hand_scene(self.model, pose, self.calib.marker_radius_mm, bottle)
        light = self._light(real)
        wall = np.array([*_WALL_TINT, bottle.alpha if bottle is not None else 0.0])
        tips_px: dict[str, np.ndarray] = {}
        share: dict[str, np.ndarray] = {}
        label_images: dict[str, np.ndarray] = {}
        for name, view in self.calib.views.items():
            uv, share[name], lab = self._render_view(img, view, scene, light, wall, labels)
            tips_px[name] = view.to_composite(uv)
            if labels:
                label_images[name] = lab
        img = self._apply_realism(img, real)
        if frame_index is not None and self.calib.frame_code is not None:
            draw_frame_code(img, self.calib.frame_code, frame_index)
        visible = {name: s >= 0.5 for name, s in share.items()}
        return RenderResult(img, config, pose, tips_px, visible, label_images, bottle, share)

    # -- drawing --------------------------------------------------------------------------------

    def _render_view(
        self, img: np.ndarray, view: View, scene, light: np.ndarray, wall_rgba: np.ndarray, labels: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray-cast one view into its region of ``img``: the tips' view pixels (6, 2), the balls' seen
        shares (6,) and the label image (h, w) (with ``labels``; else (1, 1), unused)."""
        x, y, w, h = view.region
        uv = view.project(scene.hull)
        rects = view_rects(view, uv, view.mm_per_px_at(scene.hull), scene)
        flat = outlines(view, uv, scene)
        buf = self._buffers[view.name]  # clean: shade_view resets what it used
        ro, rd = pixel_rays(view)
        own = np.zeros(len(scene.kinds), np.int64)
        args = (buf.tb, buf.ib, buf.te, buf.ie, buf.ae)
        raycast.cast_view(
            ro, rd, w, scene.kinds, scene.params, rects, flat, buf.pinhole, *args, own, buf.span
        )
        lit = np.empty((len(scene.kinds), 11))
        lit[:, :6] = round_lighting(view, scene, light)
        # the outline's constants :func:`sim.raycast._lit_round` would otherwise work out per pixel
        raycast.round_table(flat, lit)
        mats = self._materials[scene.labels[:, 1]]
        if scene.wall is not None:
            wall_rect = self._wall_rect(view, scene.wall)
            raycast.wall_hit(ro, rd, wall_rect, w, scene.wall, buf.pinhole, buf.tw, buf.span)
        # the label image only when asked for: the balls' seen pixels are counted as they are shaded
        lab = np.zeros((h, w) if labels else (1, 1), np.uint8)
        hist = np.zeros(256, np.int64)
        canvas = img[y : y + h, x : x + w]
        raycast.shade_view(
            ro, rd, w, h, scene.kinds, scene.params, self._materials, scene.labels, *args, flat, lit, mats, buf.tw,
            wall_rgba, LABEL_BOTTLE, light, canvas, buf.flip_x, buf.flip_y, lab, labels, hist, buf.span,
        )  # fmt: skip
        balls = scene.balls
        seen = hist[scene.labels[balls, 0]]
        share = np.where(own[balls] > 0, seen / np.maximum(own[balls], 1), 0.0)
        return uv[: len(balls)], share, lab

    def _wall_rect(self, view: View, wall: np.ndarray) -> np.ndarray:
        """The bottle wall's bounding rectangle (4,) in a view (x0, y0, x1, y1, clipped)."""
        cx, cy, r, z0, z1 = wall
        a = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
        ring = np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)
        pts = np.vstack([np.column_stack([ring, np.full(len(a), z)]) for z in (z0, z1)])
        uv = view.project(pts)
        w, h = view.size
        if not np.isfinite(uv).all():
            return np.array([0, 0, w, h], np.int64)
        lo, hi = np.floor(uv.min(axis=0)) - 4, np.ceil(uv.max(axis=0)) + 5
        return np.array(
            [np.clip(lo[0], 0, w), np.clip(lo[1], 0, h), np.clip(hi[0], 0, w), np.clip(hi[1], 0, h)], np.int64
        )

    def _light(self, real: Realism) -> np.ndarray:
        """The lamp for this frame (5,): unit direction toward it (hand frame), ambient and diffuse gains."""
        d = np.asarray(LIGHT_DIR, float)
        if real.light_jitter > 0:
            d = d + self.rng.normal(0.0, real.light_jitter, 3)
            d[2] = abs(d[2]) + 0.2  # the lamp stays above the hand
        d /= np.linalg.norm(d)
        return np.array([*d, LIGHT_AMBIENT, LIGHT_DIFFUSE])

    def _backdrop(self, real: Realism) -> np.ndarray:
        """A fresh copy of the frame's background: the plain tank, or one with caustics and particles."""
        if not real.tank:
            return self._background.copy()
        if not self._tank_backgrounds:
            self._tank_backgrounds = [self._caustics(np.random.default_rng(777 + k)) for k in range(4)]
        img = self._tank_backgrounds[int(self.rng.integers(len(self._tank_backgrounds)))].copy()
        for _ in range(60):  # suspended particles, a pixel or two across
            view = list(self.calib.views.values())[int(self.rng.integers(len(self.calib.views)))]
            x, y, w, h = view.region
            c = (int(x + self.rng.uniform(2, w - 2)), int(y + self.rng.uniform(2, h - 2)))
            tone = float(self.rng.uniform(60, 200))
            cv2.circle(img, c, int(self.rng.integers(1, 3)), (tone, tone, tone * 0.9), -1, cv2.LINE_AA)
        return img

    def _caustics(self, rng: np.random.Generator) -> np.ndarray:
        """The background with a caustic pattern: bright ridges of a smooth random field, stronger near
        the water's surface (the top of each view)."""
        img = self._background.astype(np.float32)
        c = self.calib
        for view in c.views.values():
            x, y, w, h = view.region
            field_ = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 9.0)
            field_ /= field_.std() + 1e-9
            ridges = np.exp(-((np.sin(2.2 * field_)) ** 2) * 18.0)
            fade = np.linspace(1.0, 0.35, h, dtype=np.float32)[:, None]
            img[y : y + h, x : x + w] += (28.0 * ridges * fade)[..., None]
        return np.clip(img, 0, 255).astype(np.uint8)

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


__all__ = [
    "LABEL_BACKGROUND",
    "LABEL_BOTTLE",
    "LABEL_BOTTLE_LABEL",
    "LABEL_FINGER",
    "LABEL_MARKER",
    "LABEL_PALM",
    "Bottle",
    "Realism",
    "RenderResult",
    "Renderer",
    "pixel_rays",
]
