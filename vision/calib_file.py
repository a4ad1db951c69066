"""The checks of a ``calib.toml`` as a pydantic model (its JSON Schema is ``softhand schema calib``).

:func:`check_calib` validates a parsed file and returns the model; :class:`vision.calib.Calibration`
is built from it. Ranges are those a camera frame allows: colours 0..255, positive sizes and scales,
finite numbers everywhere (a nan origin would reconstruct nonsense at "100 %").
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field

from checked import Strict, list_default, validate
from checked.lines import Path

Axis = Literal["+x", "-x", "+y", "-y", "+z", "-z"]
Flip = Literal["none", "horizontal", "vertical", "both"]
Rgb = Annotated[list[Annotated[int, Field(ge=0, le=255)]], Field(min_length=3, max_length=3)]
Region = Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=4, max_length=4)]
Positive = Annotated[int, Field(gt=0, le=65535)]


class ImageTable(Strict):
    """The composite frame, px."""

    width: Positive
    height: Positive


Vec3 = Annotated[list[Annotated[float, Field(ge=-1e5, le=1e5)]], Field(min_length=3, max_length=3)]

#: The keys only one camera model of a view takes.
ORTHO_KEYS = ("u_axis", "v_axis", "mm_per_px", "origin_px")
PINHOLE_KEYS = ("rvec", "tvec")


class ViewTable(Strict):
    """One mirror view: ``region`` [x, y, w, h] px in the frame, its mirror ``flip`` and its camera model:
    orthographic (``u_axis``, ``v_axis``, ``mm_per_px``, ``origin_px``) or pinhole (``rvec``, ``tvec``: hand
    frame → the view's virtual camera, Rodrigues vector and mm)."""

    model: Literal["orthographic", "pinhole"] = "orthographic"
    region: Region
    flip: Flip = "none"
    u_axis: Axis | None = None
    v_axis: Axis | None = None
    mm_per_px: Annotated[float, Field(gt=0, le=1000)] | None = None
    origin_px: (
        Annotated[list[Annotated[float, Field(ge=-65535, le=65535)]], Field(min_length=2, max_length=2)]
        | None
    ) = None
    rvec: Vec3 | None = None
    tvec: Vec3 | None = None


class CameraTable(Strict):
    """The physical camera of the pinhole views: focal lengths and principal point in composite-frame pixels,
    distortion ``[k1, k2, p1, p2, k3]`` (OpenCV's order)."""

    model: Literal["pinhole"] = "pinhole"
    fx: Annotated[float, Field(gt=0, le=1e6)]
    fy: Annotated[float, Field(gt=0, le=1e6)]
    cx: Annotated[float, Field(ge=-1e5, le=1e5)]
    cy: Annotated[float, Field(ge=-1e5, le=1e5)]
    dist: Annotated[list[Annotated[float, Field(ge=-100, le=100)]], Field(min_length=5, max_length=5)] = (
        list_default(0.0, 0.0, 0.0, 0.0, 0.0)
    )


class ViewsTable(Strict):
    unknown: ClassVar[str] = "unknown view"
    top: ViewTable | None = None
    front: ViewTable | None = None
    back: ViewTable | None = None
    left: ViewTable | None = None
    right: ViewTable | None = None


class MarkersTable(Strict):
    fingertip_rgb: Rgb = list_default(255, 140, 0)
    body_rgb: Rgb = list_default(200, 200, 190)
    marker_radius_mm: Annotated[float, Field(gt=0, le=1000)] = 8.0


class FrameCodeTable(Strict):
    """The strip where the simulated camera writes the frame index: [x, y, w, h] px and the bit count."""

    region: Region
    bits: Annotated[int, Field(ge=1, le=64)] = 32


class CalibFile(Strict):
    """A whole calib.toml."""

    image: ImageTable
    camera: CameraTable | None = None
    views: ViewsTable
    markers: MarkersTable = MarkersTable()
    frame_code: FrameCodeTable | None = None
    detector: dict[str, Any] | None = None  # checked by vision.learned.select


#: Hand axes as vectors, to refuse a view whose u and v are the same axis.
_AXIS = {a: "xyz".index(a[1]) for a in ("+x", "-x", "+y", "-y", "+z", "-z")}


def _fits(region: list[int], width: int, height: int) -> bool:
    x, y, w, h = region
    return w > 0 and h > 0 and x + w <= width and y + h <= height


def _cross(calib: CalibFile) -> Iterator[tuple[Path, str]]:
    width, height = calib.image.width, calib.image.height
    views = {n: v for n, v in calib.views if v is not None}
    if not views:
        yield ("views",), f"[views] is empty; give at least one of {', '.join(ViewsTable.model_fields)}"
    for name, v in views.items():
        yield from _model_keys(name, v, calib.camera is not None)
        if v.model == "orthographic" and v.u_axis and v.v_axis and _AXIS[v.u_axis] == _AXIS[v.v_axis]:
            yield (
                ("views", name, "v_axis"),
                f"u_axis {v.u_axis} and v_axis {v.v_axis} must be different hand axes",
            )
        if not _fits(v.region, width, height):
            yield (
                ("views", name, "region"),
                f"region {v.region} does not fit the {width}×{height} frame of [image]",
            )
    code = calib.frame_code
    if code is not None and not (
        _fits(code.region, width, height) and code.region[2] >= code.bits + 2 and code.region[3] >= 2
    ):
        yield (
            ("frame_code", "region"),
            f"[frame_code] region {code.region} does not fit the frame or its bits",
        )


def _model_keys(name: str, v: ViewTable, has_camera: bool) -> Iterator[tuple[Path, str]]:
    """The keys a view's camera model needs, and those of the other model, which it refuses."""
    need, other = (ORTHO_KEYS, PINHOLE_KEYS) if v.model == "orthographic" else (PINHOLE_KEYS, ORTHO_KEYS)
    for key in need:
        if getattr(v, key) is None:
            yield ("views", name, key), f"missing: a {v.model} view needs {', '.join(need)}"
    for key in other:
        if getattr(v, key) is not None:
            yield ("views", name, key), f"{key} is a key of the other camera model; this view is {v.model}"
    if v.model == "pinhole" and not has_camera:
        yield ("views", name, "model"), "a pinhole view needs the [camera] table (fx, fy, cx, cy, dist)"


def check_calib(data: Any, file: str, text: str | None = None) -> CalibFile:
    """The checked model of a parsed calib.toml; raises :class:`checked.FileProblems` with every problem."""
    return validate(CalibFile, data, file, text, cross=_cross)
