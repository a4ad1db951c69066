"""The rig's optical calibration (``calib.toml``): where each mirror view sits in the composite frame.

Each view is an orthographic projection of the hand frame (docs/files/calib.md): after undoing its ``flip``,
a view pixel ``(u, v)`` of a hand point ``P`` (mm) is::

    u = u0 + (P · u_axis) / mm_per_px,   v = v0 + (P · v_axis) / mm_per_px

with ``(u0, v0) = origin_px``. The camera of a view looks along ``u_axis × v_axis`` (an unmirrored image:
columns right, rows down, viewing direction into the scene), which is what depth ordering uses.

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
from vision.errors import VisionError


@dataclass(frozen=True)
class ViewCalib:
    """One mirror view: its region (x, y, w, h) in the composite frame and its projection."""

    name: str
    region: tuple[int, int, int, int]
    flip: str
    u_axis: str
    v_axis: str
    mm_per_px: float
    origin_px: tuple[float, float]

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

    @property
    def size(self) -> tuple[int, int]:
        return self.region[2], self.region[3]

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

    def to_hand(self, uv: np.ndarray) -> np.ndarray:
        """The two hand-axis coordinates (..., 2) mm along (u_axis, v_axis) of view pixels (..., 2)."""
        uv = np.asarray(uv, dtype=float)
        return (uv - np.asarray(self.origin_px)) * self.mm_per_px

    def to_composite(self, uv: np.ndarray) -> np.ndarray:
        """Composite-frame pixels (..., 2) of flipped-view pixels (..., 2): the mirror applied again."""
        uv = np.array(uv, dtype=float, copy=True)
        x, y, w, h = self.region
        if self.flip in ("horizontal", "both"):
            uv[..., 0] = (w - 1) - uv[..., 0]
        if self.flip in ("vertical", "both"):
            uv[..., 1] = (h - 1) - uv[..., 1]
        uv[..., 0] += x
        uv[..., 1] += y
        return uv

    def from_composite(self, xy: np.ndarray) -> np.ndarray:
        """Flipped-view pixels (..., 2) of composite-frame pixels (..., 2)."""
        xy = np.array(xy, dtype=float, copy=True)
        x, y, w, h = self.region
        xy[..., 0] -= x
        xy[..., 1] -= y
        if self.flip in ("horizontal", "both"):
            xy[..., 0] = (w - 1) - xy[..., 0]
        if self.flip in ("vertical", "both"):
            xy[..., 1] = (h - 1) - xy[..., 1]
        return xy

    def crop(self, frame: np.ndarray) -> np.ndarray:
        """The view (h, w, ...) cut from a composite frame with its mirror undone (a view, not a copy)."""
        x, y, w, h = self.region
        out = frame[y : y + h, x : x + w]
        if self.flip in ("horizontal", "both"):
            out = out[:, ::-1]
        if self.flip in ("vertical", "both"):
            out = out[::-1]
        return out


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
    views: dict[str, ViewCalib]
    fingertip_rgb: tuple[int, int, int] = (255, 140, 0)
    body_rgb: tuple[int, int, int] = (200, 200, 190)
    marker_radius_mm: float = 8.0
    frame_code: FrameCode | None = None
    source: str = "calib"
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "calib", text: str | None = None) -> Calibration:
        """Parse and check a calib table (parsed from ``text`` when given, so errors name lines); raises
        :class:`VisionError` naming ``where``, the line and the key of every problem."""
        try:
            c = check_calib(data, where, text)
        except FileProblems as exc:
            raise VisionError(str(exc)) from None
        views = {}
        for name in data["views"]:  # in the file's order: it is the order views are drawn and searched
            v = getattr(c.views, name)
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
        )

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


def default_calib_path() -> Path:
    """The simulated rig's calibration shipped in ``examples/calib/sim.toml``."""
    return Path(__file__).resolve().parent.parent / "examples" / "calib" / "sim.toml"


def sim_calib() -> Calibration:
    return load_calib(default_calib_path())
