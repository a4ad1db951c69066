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

import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from kinematics.frame import AXES
from vision.errors import VisionError

#: The five views of the one-camera-seven-mirror rig.
VIEWS: tuple[str, ...] = ("top", "front", "back", "left", "right")
FLIPS: tuple[str, ...] = ("none", "horizontal", "vertical", "both")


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
    def from_dict(cls, data: dict[str, Any], where: str = "calib") -> Calibration:
        """Parse and check a calib table; every error names ``where`` and the key."""
        image = _table(data, "image", where)
        width = _int(image, "width", f"{where}: [image]")
        height = _int(image, "height", f"{where}: [image]")
        views_t = _table(data, "views", where)
        if not views_t:
            raise VisionError(f"{where}: [views] is empty; give at least one of {', '.join(VIEWS)}")
        views: dict[str, ViewCalib] = {}
        for name, t in views_t.items():
            w = f"{where}: [views.{name}]"
            if name not in VIEWS:
                raise VisionError(f"{w}: unknown view (expected one of {', '.join(VIEWS)})")
            if not isinstance(t, dict):
                raise VisionError(f"{w} must be a table")
            region = _ints(t, "region", 4, w)
            flip = t.get("flip", "none")
            if flip not in FLIPS:
                raise VisionError(f"{w}: flip = {flip!r} must be one of {', '.join(FLIPS)}")
            u_axis, v_axis = t.get("u_axis"), t.get("v_axis")
            for key, ax in (("u_axis", u_axis), ("v_axis", v_axis)):
                if ax not in AXES:
                    raise VisionError(f"{w}: {key} = {ax!r} must be one of {', '.join(AXES)}")
            if abs(float(AXES[u_axis] @ AXES[v_axis])) > 0.5:
                raise VisionError(f"{w}: u_axis {u_axis} and v_axis {v_axis} must be different hand axes")
            mm = _float(t, "mm_per_px", w)
            if mm <= 0:
                raise VisionError(f"{w}: mm_per_px must be positive, got {mm}")
            origin = _floats(t, "origin_px", 2, w)
            x, y, rw, rh = region
            if rw <= 0 or rh <= 0 or x < 0 or y < 0 or x + rw > width or y + rh > height:
                raise VisionError(
                    f"{w}: region {list(region)} does not fit the {width}×{height} frame of [image]"
                )
            views[name] = ViewCalib(name, region, flip, u_axis, v_axis, mm, (origin[0], origin[1]))
        markers = data.get("markers", {})
        if not isinstance(markers, dict):
            raise VisionError(f"{where}: [markers] must be a table")
        rgb = (
            tuple(_ints(markers, "fingertip_rgb", 3, f"{where}: [markers]"))
            if "fingertip_rgb" in markers
            else None
        )
        body = tuple(_ints(markers, "body_rgb", 3, f"{where}: [markers]")) if "body_rgb" in markers else None
        radius = (
            _float(markers, "marker_radius_mm", f"{where}: [markers]")
            if "marker_radius_mm" in markers
            else 8.0
        )
        code = None
        if "frame_code" in data:
            ft = _table(data, "frame_code", where)
            region = _ints(ft, "region", 4, f"{where}: [frame_code]")
            bits = _int(ft, "bits", f"{where}: [frame_code]") if "bits" in ft else 32
            x, y, rw, rh = region
            if x < 0 or y < 0 or x + rw > width or y + rh > height or rw < bits + 2 or rh < 2:
                raise VisionError(
                    f"{where}: [frame_code] region {list(region)} does not fit the frame or its bits"
                )
            code = FrameCode(region, bits)
        return cls(
            width,
            height,
            views,
            rgb or (255, 140, 0),  # type: ignore[arg-type]
            body or (200, 200, 190),  # type: ignore[arg-type]
            radius,
            code,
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
    """Read a ``calib.toml``; errors name the file and key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise VisionError(f"{path}: calibration file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise VisionError(f"{path}: not valid TOML: {exc}") from None
    return Calibration.from_dict(data, str(path))


def default_calib_path() -> Path:
    """The simulated rig's calibration shipped in ``examples/calib/sim.toml``."""
    return Path(__file__).resolve().parent.parent / "examples" / "calib" / "sim.toml"


def sim_calib() -> Calibration:
    return load_calib(default_calib_path())


def _table(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    if key not in data:
        raise VisionError(f"{where}: missing table [{key}]")
    value = data[key]
    if not isinstance(value, dict):
        raise VisionError(f"{where}: [{key}] must be a table")
    return value


def _int(t: dict[str, Any], key: str, where: str) -> int:
    v = t.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise VisionError(f"{where}: {key} must be an integer, got {v!r}")
    return v


def _float(t: dict[str, Any], key: str, where: str) -> float:
    v = t.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise VisionError(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)


def _ints(t: dict[str, Any], key: str, n: int, where: str) -> tuple[int, ...]:
    v = t.get(key)
    if (
        not isinstance(v, list)
        or len(v) != n
        or not all(isinstance(a, int) and not isinstance(a, bool) for a in v)
    ):
        raise VisionError(f"{where}: {key} must be a list of {n} integers, got {v!r}")
    return tuple(v)


def _floats(t: dict[str, Any], key: str, n: int, where: str) -> tuple[float, ...]:
    v = t.get(key)
    if not isinstance(v, list) or len(v) != n or not all(isinstance(a, int | float) for a in v):
        raise VisionError(f"{where}: {key} must be a list of {n} numbers, got {v!r}")
    return tuple(float(a) for a in v)
