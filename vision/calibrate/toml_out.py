"""The calibration as calib.toml text (docs/files/calib.md): ``[image]``, ``[camera]``, one pinhole
``[views.NAME]`` per view, and the ``[markers]``, ``[frame_code]`` and ``[detector]`` tables of the
calibration the regions came from, unchanged."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from vision.calib import Calibration
from vision.camera_model import PinholeCamera


def _fmt(values: Iterable[float]) -> str:
    return "[" + ", ".join(f"{float(x):.9g}" for x in values) + "]"


def _value(v: object) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v}"


def calib_toml(
    base: Calibration,
    camera: PinholeCamera,
    poses: dict[str, tuple[np.ndarray, np.ndarray]],
    comments: list[str],
) -> str:
    """calib.toml text: ``camera``, each view's ``(rvec, tvec)`` (hand frame → its virtual camera) with the
    region and flip of ``base``'s view of that name, and ``comments`` as the header's lines."""
    lines = [f"# {c}" if c else "#" for c in comments]
    lines += ["", "[image]", f"width = {base.width}", f"height = {base.height}", ""]
    lines += ["[camera]", 'model = "pinhole"']
    lines += [f"{k} = {getattr(camera, k):.9g}" for k in ("fx", "fy", "cx", "cy")]
    lines += [f"dist = {_fmt(camera.dist)}"]
    for name, (rvec, tvec) in poses.items():
        view = base.views[name]
        lines += ["", f"[views.{name}]", 'model = "pinhole"', f"region = {list(view.region)}"]
        lines += [f'flip = "{view.flip}"', f"rvec = {_fmt(rvec)}", f"tvec = {_fmt(tvec)}"]
    lines += ["", "[markers]", f"fingertip_rgb = {list(base.fingertip_rgb)}"]
    lines += [f"marker_radius_mm = {base.marker_radius_mm:g}", f"body_rgb = {list(base.body_rgb)}"]
    if base.frame_code is not None:
        lines += [
            "",
            "[frame_code]",
            f"region = {list(base.frame_code.region)}",
            f"bits = {base.frame_code.bits}",
        ]
    detector = base.extra.get("detector")
    if isinstance(detector, dict) and detector:
        lines += ["", "[detector]"] + [f"{k} = {_value(v)}" for k, v in detector.items()]
    return "\n".join(lines) + "\n"


__all__ = ["calib_toml"]
