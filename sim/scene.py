"""The simulated tank's contents for one frame as ray-casting primitives (:mod:`sim.raycast`), and where each
lands in a view.

:func:`hand_scene` turns a hand pose (and a bottle) into primitive rows: one sphere per fingertip ball
(``marker_radius_mm``, centred on the finger's end), one capsule per piece of each finger's centreline (the
finger's own radius) and of each palm actuator's (10 mm), the palm body as a box, and the bottle's opaque
label as a cylinder band; the translucent wall is kept apart. Nothing else: what the geometry and
calib.toml do not define is not drawn. :func:`view_rects` bounds every primitive in a view's pixels through
the view's own camera model, so the kernels test a primitive against the rays that can meet it only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from kinematics.model import HandModel, HandPose
from sim import raycast
from sim.raycast import BAND, BOX, CAPSULE, SPHERE
from vision.outline import outline_shapes

#: Label values of the per-view label images (see :class:`sim.render.RenderResult`).
LABEL_BACKGROUND = 0
LABEL_FINGER = 1  # + finger index (1..6): finger body
LABEL_MARKER = 11  # + finger index (11..16): fingertip ball
LABEL_PALM = 20
LABEL_BOTTLE = 21
LABEL_BOTTLE_LABEL = 22

#: Material rows (:func:`materials`): the balls, the finger bodies, the palm actuators, the palm body, the
#: bottle's label.
MAT_BALL, MAT_BODY, MAT_ACTUATOR, MAT_PALM, MAT_LABEL = range(5)
PALM_RADIUS_MM = 10.0
#: Pixels added around every bounding rectangle: lens distortion and the anti-aliased rim.
RECT_MARGIN_PX = 2.5


@dataclass
class Scene:
    """One frame's primitives: ``kinds`` (P,), ``params`` (P, 8) mm, ``labels`` (P, 2) (label, material);
    ``hull`` (Q, 3) mm the points that bound them, ``hull_of`` (P, 2) each primitive's slice [a, b) of
    ``hull`` and ``pad_mm`` (P,) how far beyond its points it reaches; ``balls`` (6,) the rows of the
    fingertip balls; ``wall`` (5,) the bottle's wall (centre x, y, radius, z0, z1) or None."""

    kinds: np.ndarray
    params: np.ndarray
    labels: np.ndarray
    hull: np.ndarray
    hull_of: np.ndarray
    pad_mm: np.ndarray
    balls: np.ndarray
    wall: np.ndarray | None
    chained: np.ndarray


def materials(body_bgr: np.ndarray, ball_bgr: np.ndarray) -> np.ndarray:
    """The material table (5, 4): albedo B, G, R (0..255) and gloss (share of a white highlight)."""
    return np.array(
        [
            [*ball_bgr, 0.35],  # the balls: glossy plastic
            [*body_bgr, 0.12],  # silicone
            [*(body_bgr * 0.85), 0.10],
            [*(body_bgr * 0.72), 0.05],
            [40.0, 90.0, 170.0, 0.05],  # the bottle's label (BGR)
        ]
    )


def _ring(cx: float, cy: float, r: float, z: float, n: int = 16) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full(n, z)], axis=1)


def hand_scene(model: HandModel, pose: HandPose, marker_radius_mm: float, bottle=None) -> Scene:
    """The primitives of a hand pose (and ``bottle``, a :class:`sim.render.Bottle`), hand frame, mm."""
    radii = np.array([g.radius_mm for g in model.geometry.fingers])  # (6,)
    nf, n, _ = pose.centrelines.shape
    npalm = pose.palm_centrelines.shape[0]
    rows: list[np.ndarray] = []
    kinds: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    # balls: centre, radius
    balls = np.zeros((nf, 8))
    balls[:, :3], balls[:, 3] = pose.tips, marker_radius_mm
    rows.append(balls)
    kinds.append(np.full(nf, SPHERE))
    labels.append(np.stack([11 + np.arange(nf), np.full(nf, MAT_BALL)], axis=1))
    # capsules along the centrelines: fingers then palm actuators
    for lines, rad, lab, mat in (
        (pose.centrelines, np.repeat(radii, n - 1), np.repeat(1 + np.arange(nf), n - 1), MAT_BODY),
        (
            pose.palm_centrelines,
            np.full(npalm * (n - 1), PALM_RADIUS_MM),
            np.full(npalm * (n - 1), LABEL_PALM),
            MAT_ACTUATOR,
        ),
    ):
        caps = np.zeros((len(rad), 8))
        caps[:, :3] = lines[:, :-1].reshape(-1, 3)
        caps[:, 3:6] = lines[:, 1:].reshape(-1, 3)
        caps[:, 6] = rad
        rows.append(caps)
        kinds.append(np.full(len(rad), CAPSULE))
        labels.append(np.stack([lab, np.full(len(rad), mat)], axis=1))
    b = model.geometry.body
    box = np.array(
        [[-b.thickness_mm / 2, -b.width_mm / 2, 0.0, b.thickness_mm / 2, b.width_mm / 2, b.height_mm, 0, 0]]
    )
    rows.append(box)
    kinds.append(np.array([BOX]))
    labels.append(np.array([[LABEL_PALM, MAT_PALM]]))
    hull = [pose.tips, pose.centrelines.reshape(-1, 3), pose.palm_centrelines.reshape(-1, 3)]
    corners = np.array([[x, y, z] for x in box[0, [0, 3]] for y in box[0, [1, 4]] for z in box[0, [2, 5]]])
    hull.append(corners)
    wall = None
    if bottle is not None:
        cx, cy = bottle.centre_mm
        z0, z1 = bottle.label_z_mm
        rows.append(np.array([[cx, cy, bottle.radius_mm, z0, z1, 0, 0, 0]]))
        kinds.append(np.array([BAND]))
        labels.append(np.array([[LABEL_BOTTLE_LABEL, MAT_LABEL]]))
        hull.append(np.vstack([_ring(cx, cy, bottle.radius_mm, z) for z in (z0, z1)]))
        wall = np.array([cx, cy, bottle.radius_mm, *bottle.z_range_mm])
    # each primitive's hull points: a ball its centre, a capsule its two ends, the box its corners
    i_fing = nf + np.arange(nf)[:, None] * n + np.arange(n - 1)[None]
    i_palm = nf + nf * n + np.arange(npalm)[:, None] * n + np.arange(n - 1)[None]
    starts = np.concatenate([np.arange(nf), i_fing.ravel(), i_palm.ravel()])
    stops = np.concatenate([np.arange(nf) + 1, i_fing.ravel() + 2, i_palm.ravel() + 2])
    q = nf + nf * n + npalm * n
    starts, stops = np.append(starts, q), np.append(stops, q + 8)
    pad = np.concatenate([balls[:, 3], rows[1][:, 6], rows[2][:, 6], [0.0]])
    if bottle is not None:
        starts, stops = np.append(starts, q + 8), np.append(stops, q + 8 + 32)
        pad = np.append(pad, bottle.radius_mm * (1.0 - np.cos(np.pi / 16)))
    chained = np.zeros(len(pad), bool)
    first = np.zeros((nf + npalm, n - 1), bool)
    first[:, 1:] = True
    chained[nf : nf + (nf + npalm) * (n - 1)] = first.ravel()
    return Scene(
        np.concatenate(kinds).astype(np.int64),
        np.vstack(rows),
        np.vstack(labels).astype(np.int64),
        np.vstack(hull),
        np.stack([starts, stops], axis=1),
        pad,
        np.arange(nf),
        wall,
        chained,
    )


def view_rects(view, points_uv: np.ndarray, scale: np.ndarray, scene: Scene) -> np.ndarray:
    """The bounding rectangles (P, 4) int64 (x0, y0, x1, y1; ends exclusive, clipped to the view) of the
    scene's primitives in a view: ``points_uv`` (Q, 2) the hull's pixels and ``scale`` (Q,) mm per pixel
    there (``view.project``, ``view.mm_per_px_at``)."""
    w, h = view.size
    # 12 %: an outline off the optical axis is an ellipse up to ~6 % longer than the scale says
    rect = np.empty((len(scene.hull_of), 4), np.int64)
    raycast.bound_rects(
        np.ascontiguousarray(points_uv, float), np.ascontiguousarray(scale, float), scene.hull_of,
        np.ascontiguousarray(scene.pad_mm, float), 1.12, RECT_MARGIN_PX, w, h, rect,
    )  # fmt: skip
    return rect


def outlines(view, points_uv: np.ndarray, scene: Scene) -> np.ndarray:
    """Per primitive (P, 13): a ball's or capsule's outline in a view: its ends (u, v), (u, v) px, its
    round radius px at each end, the ray distance mm of each end (``view.distance``: the depth along an
    orthographic view's parallel rays), 1 where its start cap is drawn, and the symmetric map (m00, m01,
    m11) that makes the outline round with its largest stretch. Rows of the other primitives are zero.
    ``points_uv`` (Q, 2): ``view.project(scene.hull)``.

    A ball's outline is what its tangent cone from the view's camera centre cuts out, through the view's
    own model, lens distortion included (:func:`vision.ball_refit.outline_shapes`): off the optical axis
    an ellipse, longer along the radius from the principal point, its centre a little farther out than
    the centre's projection. A capsule is the union of balls along its axis, so its outline is bounded
    by its end balls' outlines and their tangents; one map per piece (the mean of its ends': a piece is
    a few mm long, the shape changes by far less than a pixel along it). An orthographic view's outlines
    are circles of ``radius / mm_per_px`` about the projected points."""
    round_, ends, first, inverse = _outline_topology(scene)
    pts = scene.hull[ends]
    r = np.concatenate([scene.pad_mm[round_]] * 2)
    offset, shape, rho = outline_shapes(view, pts[first], r[first])
    out = np.zeros((len(scene.kinds), 13))
    raycast.outline_rows(
        np.ascontiguousarray(points_uv, float), ends, inverse, round_, scene.chained, offset, shape, rho,
        view.distance(pts), out,
    )  # fmt: skip
    return out


#: per scene layout (the primitives' kinds and hull slices, the same every frame of a hand model):
#: :func:`_outline_topology`'s arrays
_TOPOLOGY: dict[bytes, tuple[np.ndarray, ...]] = {}


def _outline_topology(scene: Scene) -> tuple[np.ndarray, ...]:
    """The balls and capsules (m,), their ends' hull points (2m,) (all starts, then all ends), one place
    in those of each distinct point (its outline is worked out once: a chain's pieces share their
    ends) and where each end's point is among the distinct ones (2m,). Kept per layout."""
    key = scene.kinds.tobytes() + scene.hull_of.tobytes()
    got = _TOPOLOGY.get(key)
    if got is None:
        a, b = scene.hull_of[:, 0], scene.hull_of[:, 1] - 1
        round_ = np.flatnonzero(scene.kinds <= CAPSULE)
        ends = np.concatenate([a[round_], b[round_]])
        distinct, inverse = np.unique(ends, return_inverse=True)
        first = np.zeros(len(distinct), np.intp)
        first[inverse] = np.arange(len(ends))
        got = (round_.astype(np.int64), ends.astype(np.int64), first, inverse.astype(np.int64))
        if len(_TOPOLOGY) > 16:
            _TOPOLOGY.clear()
        _TOPOLOGY[key] = got
    return got


@lru_cache(maxsize=32)
def _parallel_frame(view) -> np.ndarray:
    """An orthographic view's frame (3, 3), rows x, y, z (hand frame): x across the line of sight along
    the view's columns, y = sight × x, z toward the camera. Kept per view (it is the same every frame,
    and its numpy calls cost more than the frame's lighting)."""
    u, d = view.u_vec, view.look
    ex = u - (d @ u) * d
    ex /= np.linalg.norm(ex)
    frame = np.stack([ex, np.cross(d, ex), -d])
    frame.flags.writeable = False
    return frame


def round_lighting(view, scene: Scene, light: np.ndarray) -> np.ndarray:
    """Per primitive (P, 6): the directions toward the light and of the half vector (light + toward the
    camera) in the primitive's own frame, for :func:`sim.raycast._lit_round`: x across the line of sight
    along the view's columns, y along its rows, z toward the camera. The line of sight is the ray to the
    primitive's centre (a ball's centre, a capsule's middle; an orthographic view's rays are parallel),
    so a ball or tube is shaded as its outline's offsets give its normal, without a ray per pixel.
    ``light`` (5,): unit direction toward the lamp (hand frame) first."""
    lamp = np.asarray(light[:3], dtype=float)
    u = view.u_vec
    if view.model != "pinhole":  # parallel rays: one frame for every primitive
        d = view.look
        half = lamp - d
        half /= max(np.linalg.norm(half), 1e-12)
        frame = _parallel_frame(view)
        row = np.concatenate([frame @ lamp, frame @ half])
        return np.tile(row, (len(scene.kinds), 1))
    # compiled (sim.raycast.pinhole_lighting): a dozen numpy calls on (P, 3) arrays cost 0.2 ms a view;
    # the sums in their order, where numpy's matrix products may differ in the last bit
    out = np.empty((len(scene.kinds), 6))
    raycast.pinhole_lighting(scene.hull, scene.hull_of, view.center, u, lamp, out)
    return out


__all__ = [
    "LABEL_BACKGROUND",
    "LABEL_BOTTLE",
    "LABEL_BOTTLE_LABEL",
    "LABEL_FINGER",
    "LABEL_MARKER",
    "LABEL_PALM",
    "Scene",
    "hand_scene",
    "materials",
    "outlines",
    "round_lighting",
    "view_rects",
]
