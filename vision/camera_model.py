"""The projective camera model of a view: a pinhole camera with lens distortion, in OpenCV's conventions.

The rig has one physical camera; a mirror view is a *virtual camera* behind its mirror. Seen through one
mirror the image is mirrored (an improper transform), and the view's ``flip`` (docs/files/calib.md) undoes
that, so after the flip every view is the image of an ordinary pinhole camera with a proper rotation. That
virtual camera is what a view states: ``rvec``/``tvec`` (Rodrigues rotation vector and translation, mm) take a
hand-frame point ``P`` to the virtual camera's frame, ``X = R P + t`` (x right along the flipped view's
columns, y down its rows, z forward, into the scene), and OpenCV's ``projectPoints`` with the view's
intrinsics gives its pixel in the flipped view.

The intrinsics belong to the physical camera (``[camera]``: fx, fy, cx, cy in composite-frame pixels, and
distortion k1 k2 p1 p2 k3) and are shared by every view; :func:`view_intrinsics` expresses them in one flipped
view's pixels. A horizontal flip maps the composite column ``X`` to ``u = (x + w − 1) − X`` (region ``x, w``),
so ``cx_view = (x + w − 1) − cx``; and it negates the normalised x, so the tangential term ``p2`` changes sign
(``x_d = x (1 + k1 r² + …) + 2 p1 x y + p2 (r² + 2 x²)``); a vertical flip does the same to ``cy`` and ``p1``.

Pixel coordinates are continuous, with pixel centres at integers, as OpenCV's. Millimetres throughout.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from vision.view_region import ViewRegion


@dataclass(frozen=True)
class PinholeCamera:
    """The physical camera: focal lengths and principal point in composite-frame pixels, and its distortion
    ``(k1, k2, p1, p2, k3)`` (OpenCV's order)."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        """K (3, 3) in composite-frame pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def view_intrinsics(
    camera: PinholeCamera, region: tuple[int, int, int, int], flip: str
) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) and distortion (5,) of ``camera`` in the pixels of a view cut at ``region`` and flipped."""
    x, y, w, h = region
    cx, cy = camera.cx - x, camera.cy - y
    k1, k2, p1, p2, k3 = camera.dist
    if flip in ("horizontal", "both"):
        cx, p2 = (w - 1) - cx, -p2
    if flip in ("vertical", "both"):
        cy, p1 = (h - 1) - cy, -p1
    k = np.array([[camera.fx, 0.0, cx], [0.0, camera.fy, cy], [0.0, 0.0, 1.0]])
    return k, np.array([k1, k2, p1, p2, k3], dtype=float)


@dataclass(frozen=True)
class PinholeView(ViewRegion):
    """One view as a pinhole (virtual) camera: ``rvec``, ``tvec`` from the hand frame to it (mm)."""

    camera: PinholeCamera
    rvec: tuple[float, float, float]
    tvec: tuple[float, float, float]

    model = "pinhole"

    @cached_property
    def intrinsics(self) -> tuple[np.ndarray, np.ndarray]:
        """The view's K (3, 3) and distortion (5,), in flipped-view pixels."""
        return view_intrinsics(self.camera, self.region, self.flip)

    @cached_property
    def rotation(self) -> np.ndarray:
        """R (3, 3): hand frame → the view's camera frame."""
        r, _ = cv2.Rodrigues(np.asarray(self.rvec, dtype=float).reshape(3, 1))
        return r

    @cached_property
    def translation(self) -> np.ndarray:
        return np.asarray(self.tvec, dtype=float)

    @cached_property
    def center(self) -> np.ndarray:
        """The virtual camera's centre (3,) in the hand frame, mm: ``−Rᵀ t``."""
        return -self.rotation.T @ self.translation

    @cached_property
    def look(self) -> np.ndarray:
        """The optical axis (3,) in the hand frame (the camera's +z)."""
        return self.rotation[2].copy()

    @cached_property
    def u_vec(self) -> np.ndarray:
        """The hand direction (3,) along the flipped view's columns at the principal point (camera +x)."""
        return self.rotation[0].copy()

    @cached_property
    def v_vec(self) -> np.ndarray:
        """The hand direction (3,) along the flipped view's rows at the principal point (camera +y)."""
        return self.rotation[1].copy()

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Hand points (..., 3) mm in the view's camera frame (..., 3) mm."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def project(self, points: np.ndarray) -> np.ndarray:
        """Flipped-view pixels (..., 2) of hand points (..., 3) mm (lens distortion included). Points behind
        the camera project to nan."""
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 3)
        if flat.shape[0] == 0:
            return np.zeros((*p.shape[:-1], 2))
        k, dist = self.intrinsics
        uv, _ = cv2.projectPoints(
            flat.reshape(-1, 1, 3), np.asarray(self.rvec, float), self.translation, k, dist
        )
        uv = uv.reshape(-1, 2)
        uv[self.to_camera(flat)[:, 2] <= 0] = np.nan
        return uv.reshape((*p.shape[:-1], 2))

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Distance along the optical axis (...,) mm: larger is farther from the camera."""
        return self.to_camera(points)[..., 2]

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Euclidean distance (...,) mm from the camera centre: what hides what along a ray."""
        return np.linalg.norm(np.asarray(points, dtype=float) - self.center, axis=-1)

    def mm_per_px_at(self, points: np.ndarray) -> np.ndarray:
        """The local scale (...,) mm per pixel at hand points (..., 3): depth over the mean focal length
        (distortion neglected; it changes the scale by its few per cent at the frame's edges)."""
        k, _ = self.intrinsics
        return self.depth(points) / (0.5 * (k[0, 0] + k[1, 1]))

    @cached_property
    def mm_per_px(self) -> float:
        """The scale at the hand frame's origin, mm per pixel: a single figure for code that needs one (sizes
        of search windows); geometry uses :meth:`mm_per_px_at` or :meth:`rays`."""
        return float(self.mm_per_px_at(np.zeros(3)))

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-projection of flipped-view pixels (N, 2): a point on each ray (N, 3), here the camera centre,
        and unit directions (N, 3) away from the camera, in the hand frame (distortion undone by OpenCV's
        ``undistortPoints``)."""
        uv = np.asarray(uv, dtype=float).reshape(-1, 1, 2)
        k, dist = self.intrinsics
        norm = cv2.undistortPoints(uv, k, dist).reshape(-1, 2)
        d_cam = np.column_stack([norm, np.ones(len(norm))])
        d = d_cam @ self.rotation  # Rᵀ d for each row
        return np.repeat(self.center[None], len(d), axis=0), d / np.linalg.norm(d, axis=1, keepdims=True)


__all__ = ["PinholeCamera", "PinholeView", "view_intrinsics"]
