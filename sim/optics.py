"""The simulated rig's projective optics: one pinhole camera seeing the hand through mirrors, built to agree
with the orthographic calibration at the hand's centre.

:func:`pinhole_views` places each view's virtual camera (docs/files/calib.md, "pinhole") on the viewing
direction of the orthographic view of the same name: same image axes (camera x along ``u_axis``, y along
``v_axis``, z along ``u_axis × v_axis``), at the distance where the shared focal length gives the orthographic
view's scale at ``centre_mm``, and shifted so that ``centre_mm`` lands on the same pixel. Near the centre the two
models agree; fingertips 60–85 mm away from it move by millimetres, as they do on a real rig.
:func:`pinhole_toml` writes the result as a calib.toml (``examples/calib/sim_pinhole.toml`` is its output).
"""

from __future__ import annotations

import cv2
import numpy as np

from vision.calib import Calibration, ViewCalib
from vision.camera_model import PinholeCamera, view_intrinsics

#: The simulated camera: 1280×960, a 1400 px focal length (views at 590–670 mm), mild barrel distortion.
SIM_CAMERA = PinholeCamera(1400.0, 1400.0, 639.5, 479.5, (-0.08, 0.02, 0.0004, -0.0003, 0.0))
#: The point of the hand where the pinhole views agree with the orthographic ones, mm (mid-finger height).
SIM_CENTRE_MM = (0.0, 0.0, 55.0)


def pinhole_pose(
    view: ViewCalib, camera: PinholeCamera, centre_mm: tuple[float, float, float] = SIM_CENTRE_MM
) -> tuple[np.ndarray, np.ndarray]:
    """rvec (3,) and tvec (3,) mm of the virtual camera that sees ``centre_mm`` where the orthographic ``view``
    puts it (the same pixel, lens distortion included), along the orthographic viewing direction, and at the
    distance that gives the orthographic scale there. The camera is the axis-aligned one (x along ``u_axis``,
    y along ``v_axis``) tilted by the least rotation that brings the centre's pixel ray onto ``look``."""
    centre = np.asarray(centre_mm, dtype=float)
    k, dist = view_intrinsics(camera, view.region, view.flip)
    uv = view.project(centre).reshape(1, 1, 2)
    xn, yn = cv2.undistortPoints(uv, k, dist).ravel()
    ray = np.array([xn, yn, 1.0]) / np.linalg.norm([xn, yn, 1.0])  # the centre's ray, camera frame
    axis = np.cross([0.0, 0.0, 1.0], ray)
    angle = np.arcsin(np.clip(np.linalg.norm(axis), -1.0, 1.0))
    tilt, _ = cv2.Rodrigues(axis / max(np.linalg.norm(axis), 1e-300) * angle)  # e_z → ray
    r = tilt @ np.stack([view.u_vec, view.v_vec, view.look])
    distance = k[0, 0] * view.mm_per_px / ray[2]  # depth f·mm_per_px: the orthographic scale there
    rvec, _ = cv2.Rodrigues(r)
    return rvec.ravel(), distance * ray - r @ centre


def _fmt(values) -> str:
    return "[" + ", ".join(f"{float(x):.6g}" for x in values) + "]"


def pinhole_toml(ortho: Calibration, camera: PinholeCamera = SIM_CAMERA) -> str:
    """The calib.toml text of ``ortho`` with every view made pinhole (markers, frame code and image kept)."""
    lines = [
        "# Calibration of the simulated mirror rig as a pinhole camera seen through mirrors (its true optics).",
        "# Written by sim.optics.pinhole_toml from the orthographic examples/calib/sim.toml; format: docs/files/calib.md.",
        "",
        "[image]",
        f"width = {ortho.width}",
        f"height = {ortho.height}",
        "",
        "[camera]                      # the physical camera, composite-frame pixels; distortion k1 k2 p1 p2 k3",
        'model = "pinhole"',
        f"fx = {camera.fx:g}",
        f"fy = {camera.fy:g}",
        f"cx = {camera.cx:g}",
        f"cy = {camera.cy:g}",
        f"dist = {_fmt(camera.dist)}",
    ]
    for name, view in ortho.views.items():
        assert isinstance(view, ViewCalib)
        rvec, tvec = pinhole_pose(view, camera)
        lines += [
            "",
            f"[views.{name}]",
            'model = "pinhole"',
            f"region = {list(view.region)}",
            f'flip = "{view.flip}"',
            f"rvec = {_fmt(rvec)}",
            f"tvec = {_fmt(tvec)}",
        ]
    lines += [
        "",
        "[markers]",
        f"fingertip_rgb = {list(ortho.fingertip_rgb)}",
        f"marker_radius_mm = {ortho.marker_radius_mm:g}",
        f"body_rgb = {list(ortho.body_rgb)}",
    ]
    if ortho.frame_code is not None:
        lines += [
            "",
            "[frame_code]",
            f"region = {list(ortho.frame_code.region)}",
            f"bits = {ortho.frame_code.bits}",
        ]
    return "\n".join(lines) + "\n"


__all__ = ["SIM_CAMERA", "SIM_CENTRE_MM", "pinhole_pose", "pinhole_toml"]
