"""The rig's optical calibration (``calib.toml``): where each mirror view sits in the composite frame, and
its camera model (docs/files/calib.md).

A view is **orthographic** (the paper's pixel/length calibration): after undoing its ``flip``, a view pixel
``(u, v)`` of a hand point ``P`` (mm) is::

    u = u0 + (P · u_axis) / mm_per_px,   v = v0 + (P · v_axis) / mm_per_px

with ``(u0, v0) = origin_px``; its camera looks along ``u_axis × v_axis`` (columns right, rows down, viewing
direction into the scene), which is what depth ordering uses. Or it is **pinhole**
(:class:`vision.camera_model.PinholeView`): a virtual camera behind its mirror, with the physical camera's
intrinsics and distortion (``[camera]``) and its own ``rvec``/``tvec``. Both kinds offer ``project``,
``depth``, ``distance``, ``mm_per_px_at``, ``rays`` and ``look``.

Optional keys beyond the views (docs/files/calib.md): ``[markers] marker_radius_mm``, ``body_rgb``;
``[frame_code] region = [x, y, w, h]`` and ``bits``, the strip where the simulated camera draws the
frame index; ``[detector]``, which detector runs (kept in ``extra``, read by :mod:`vision.learned.select`).
Pixel coordinates are continuous with pixel centres at integers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from checked import FileProblems, parse_toml, read_text
from kinematics.frame import AXES
from vision.calib_file import check_calib
from vision.camera_model import PinholeCamera, PinholeView
from vision.errors import VisionError
from vision.view_region import ViewRegion


@dataclass(frozen=True)
class ViewCalib(ViewRegion):
    """One view as the paper's orthographic projection: its axes, scale and origin (docs/files/calib.md)."""

    u_axis: str
    v_axis: str
    mm_per_px: float
    origin_px: tuple[float, float]

    model = "orthographic"

    @cached_property
    def u_vec(self) -> np.ndarray:
        return AXES[self.u_axis].copy()

    @cached_property
    def v_vec(self) -> np.ndarray:
        return AXES[self.v_axis].copy()

    @cached_property
    def look(self) -> np.ndarray:
        """The viewing direction (3,) in the hand frame: depth grows along it."""
        return np.cross(self.u_vec, self.v_vec)

    @cached_property
    def _uv_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The view's axes as columns (3, 2) and its origin (2,) px, for :meth:`project`."""
        return np.stack([self.u_vec, self.v_vec], axis=1), np.asarray(self.origin_px, dtype=float)

    def project(self, points: np.ndarray) -> np.ndarray:
        """View pixels (..., 2) (flipped view, continuous) of hand points (..., 3) mm."""
        axes, origin = self._uv_axes
        return origin + (np.asarray(points, dtype=float) @ axes) / self.mm_per_px

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Distance along the viewing direction (...,) mm: larger is farther from the camera."""
        return np.asarray(points, dtype=float) @ self.look

    def distance(self, points: np.ndarray) -> np.ndarray:
        """What hides what along a ray (...,) mm: for parallel rays, the depth."""
        return self.depth(points)

    def mm_per_px_at(self, points: np.ndarray) -> np.ndarray:
        """The scale (...,) mm per pixel at hand points (..., 3): one figure for the whole view."""
        return np.full(np.shape(points)[:-1], self.mm_per_px)

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-projection of flipped-view pixels (N, 2): a point on each ray (N, 3) (in the plane through the
        hand origin normal to :attr:`look`) and the unit directions (N, 3), all :attr:`look`."""
        ab = self.to_hand(np.asarray(uv, dtype=float).reshape(-1, 2))
        points = ab[:, :1] * self.u_vec + ab[:, 1:] * self.v_vec
        return points, np.repeat(self.look[None], len(points), axis=0)

    def to_hand(self, uv: np.ndarray) -> np.ndarray:
        """The two hand-axis coordinates (..., 2) mm along (u_axis, v_axis) of view pixels (..., 2)."""
        uv = np.asarray(uv, dtype=float)
        return (uv - np.asarray(self.origin_px)) * self.mm_per_px


#: A view of either camera model: both have project, depth, distance, mm_per_px_at, rays, look and the
#: region's to_composite/from_composite/crop.
View = ViewCalib | PinholeView


@dataclass(frozen=True)
class FrameCode:
    """The strip outside the views where the simulated camera writes the frame index as bits."""

    region: tuple[int, int, int, int]
    bits: int = 32


@dataclass(frozen=True)
class Calibration:
    """A whole ``calib.toml``: composite frame size, the views, marker colours and the frame-code strip."""

    width: int
    height: int
    views: dict[str, View]
    fingertip_rgb: tuple[int, int, int] = (255, 140, 0)
    body_rgb: tuple[int, int, int] = (200, 200, 190)
    marker_radius_mm: float = 8.0
    frame_code: FrameCode | None = None
    source: str = "calib"
    extra: dict[str, Any] = field(default_factory=dict)
    camera: PinholeCamera | None = None  # the physical camera of the pinhole views ([camera])

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "calib", text: str | None = None) -> Calibration:
        """Parse and check a calib table (parsed from ``text`` when given, so errors name lines); raises
        :class:`VisionError` naming ``where``, the line and the key of every problem."""
        try:
            c = check_calib(data, where, text)
        except FileProblems as exc:
            raise VisionError(str(exc)) from None
        camera = None
        if c.camera is not None:
            k = c.camera
            camera = PinholeCamera(k.fx, k.fy, k.cx, k.cy, tuple(k.dist))  # type: ignore[arg-type]
        views: dict[str, View] = {}
        for name in data["views"]:  # in the file's order: it is the order views are drawn and searched
            v = getattr(c.views, name)
            if v.model == "pinhole":
                assert camera is not None  # check_calib refuses a pinhole view without [camera]
                views[name] = PinholeView(
                    name,
                    tuple(v.region),
                    v.flip,
                    camera,
                    tuple(v.rvec),
                    tuple(v.tvec),  # type: ignore[arg-type]
                )
            else:
                views[name] = ViewCalib(
                    name, tuple(v.region), v.flip, v.u_axis, v.v_axis, v.mm_per_px, tuple(v.origin_px)
                )
        code = c.frame_code
        m = c.markers
        return cls(
            c.image.width,
            c.image.height,
            views,  # type: ignore[arg-type]
            tuple(m.fingertip_rgb),  # type: ignore[arg-type]
            tuple(m.body_rgb),  # type: ignore[arg-type]
            m.marker_radius_mm,
            None if code is None else FrameCode(tuple(code.region), code.bits),  # type: ignore[arg-type]
            where,
            {"detector": data["detector"]} if "detector" in data else {},  # checked by vision.learned.select
            camera,
        )

    @property
    def models(self) -> set[str]:
        """The camera models of the views: {"orthographic"}, {"pinhole"} or both."""
        return {v.model for v in self.views.values()}

    def check_frame(self, frame: np.ndarray, where: str = "frame") -> None:
        """Raise :class:`VisionError` unless ``frame`` is an (height, width, 3) uint8 image of this calibration."""
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            raise VisionError(f"{where}: expected a uint8 image, got {type(frame).__name__}")
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise VisionError(f"{where}: expected a colour image (H, W, 3), got shape {frame.shape}")
        h, w = frame.shape[:2]
        if (w, h) != (self.width, self.height):
            raise VisionError(
                f"{where}: frame is {w}×{h} but {self.source} is for {self.width}×{self.height}; "
                "use the calibration made for this camera"
            )


def load_calib(path: str | Path) -> Calibration:
    """Read a ``calib.toml`` through the guarded path (size, binary, encoding, nesting); errors name the file,
    line and key."""
    path = Path(path)
    try:
        text = read_text(path, "calibration (calib.toml)")
        data = parse_toml(text, str(path))
    except FileNotFoundError:
        raise VisionError(f"{path}: calibration file not found") from None
    except OSError as exc:
        raise VisionError(
            f"{path}: cannot read the calibration file ({exc.strerror}); check the path"
        ) from None
    except FileProblems as exc:
        raise VisionError(str(exc)) from None
    if "image" not in data and {"transport", "channels"} & set(data):
        # a rig file given where a calibration belongs: say so, rather than "missing table [image]"
        raise VisionError(
            f"{path}: this is a rig file ([transport], [channels]), not a calibration; a calib.toml has "
            "[image] (the camera frame) and [views.NAME] tables (the mirror views), like "
            "examples/calib/sim.toml; a rig file names its calibration in [camera] calib"
        )
    return Calibration.from_dict(data, str(path), text)


_EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "calib"


def default_calib_path() -> Path:
    """The simulated rig's calibration shipped in ``examples/calib/sim.toml``."""
    return _EXAMPLES / "sim.toml"


def ortho_calib_path() -> Path:
    """The simulated rig's orthographic calibration (the paper's pixel/length scale per view)."""
    return _EXAMPLES / "sim.toml"


def pinhole_calib_path() -> Path:
    """The simulated rig's pinhole calibration (its true optics, written by ``sim.optics.pinhole_toml``)."""
    return _EXAMPLES / "sim_pinhole.toml"


def sim_calib() -> Calibration:
    return load_calib(default_calib_path())
