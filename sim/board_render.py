"""The simulated camera filming a ChArUco board in the tank, for calibration tests and ``softhand calibrate``.

:func:`render_board` draws the printed board (:mod:`vision.charuco`) at a pose in the hand frame into every
view of a calibration, through the view's own camera model (pinhole with its lens distortion, or
orthographic), with each view's mirror flip, and nothing else in the tank (occlusion by the hand ignored).
Every view pixel is cast as a ray (``view.rays``), intersected with the board's plane and given the board's
grey there (bilinear from a texture made at about twice the view's resolution, so the squares' edges are
anti-aliased as a camera's would be); the printed side faces the board's −z (OpenCV's convention), and a
view that sees the back sees the plain back of the board.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from vision.calib import Calibration, View
from vision.charuco import MARGIN_MM, board_texture

_WATER_BGR = (118, 104, 52)
_RIG_BGR = (38, 38, 40)
_BACK_GREY = 150  # the unprinted back of the board
_PAPER_GAIN = np.array([0.92, 0.95, 0.97])  # white paper under the tank's blue-green light, BGR


def board_pose_matrix(rvec, tvec) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3) and t (3,) mm of a board pose: a board point ``b`` (mm, board frame) is ``R b + t`` in the
    hand frame."""
    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    return r, np.asarray(tvec, dtype=float).reshape(3)


def render_board(
    calib: Calibration,
    board: cv2.aruco.CharucoBoard,
    rvec,
    tvec,
    margin_mm: float = MARGIN_MM,
) -> np.ndarray:
    """The composite frame (height, width, 3) uint8 BGR of ``board`` at pose ``rvec``, ``tvec`` (board frame
    → hand frame, Rodrigues vector and mm) seen in every view of ``calib``."""
    image = np.full((calib.height, calib.width, 3), _RIG_BGR, np.uint8)
    rot, t = board_pose_matrix(rvec, tvec)
    for view in calib.views.values():
        view.crop(image)[:] = _render_view(view, board, rot, t, margin_mm)
    return image


@lru_cache(maxsize=16)
def _pixel_rays(view: View) -> tuple[np.ndarray, np.ndarray]:
    """The ray of every pixel of a view (hand frame, mm), kept per view since undoing the lens distortion of
    every pixel is most of the work: its points (3, h, w) and unit directions (3, h, w), float32, one
    component per plane so that a frame's arithmetic runs on whole contiguous planes."""
    w, h = view.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    points, dirs = view.rays(np.stack([u.ravel(), v.ravel()], axis=1))
    planes = [np.ascontiguousarray(a.T.reshape(3, h, w), dtype=np.float32) for a in (points, dirs)]
    return planes[0], planes[1]


def _in_board_frame(planes: np.ndarray, rot_t: np.ndarray, offset: np.ndarray) -> list[np.ndarray]:
    """``rot_t @ (x + offset)`` of every pixel's vector ``x`` (3, h, w): three (h, w) float32 planes."""
    x = [planes[j] + np.float32(offset[j]) if offset[j] else planes[j] for j in range(3)]
    return [
        np.float32(rot_t[k, 0]) * x[0] + np.float32(rot_t[k, 1]) * x[1] + np.float32(rot_t[k, 2]) * x[2]
        for k in range(3)
    ]


def _render_view(
    view: View, board: cv2.aruco.CharucoBoard, rot: np.ndarray, t: np.ndarray, margin_mm: float
) -> np.ndarray:
    """One view (h, w, 3) uint8 in flipped-view pixels."""
    w, h = view.size
    origins, dirs = _pixel_rays(view)
    # in the board's frame each ray is a + s·e; it meets the board's plane (z = 0) at s = −a_z / e_z
    a = _in_board_frame(origins, rot.T, -t)
    e = _in_board_frame(dirs, rot.T, np.zeros(3))
    # rays along the board's plane never meet it (s infinite, their coordinates NaN: outside the board)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -a[2] / e[2]
        bx = a[0] + s * e[0]
        by = a[1] + s * e[1]
    # a pinhole camera sees only what is in front of it; an orthographic view's ray points lie on a plane
    # through the hand's origin, and the board may be on either side of it
    ahead = (s > 0) if view.model == "pinhole" else np.isfinite(s)
    cols, rows = board.getChessboardSize()
    square = float(board.getSquareLength())
    on = (
        ahead
        & (bx >= -margin_mm)
        & (bx <= cols * square + margin_mm)
        & (by >= -margin_mm)
        & (by <= rows * square + margin_mm)
    )
    # the texture at about the view's resolution on the board (anti-aliased by area averaging), sampled
    # bilinearly: a camera pixel integrates the board over its footprint, as this does roughly
    centre = rot @ np.array([cols * square / 2, rows * square / 2, 0.0]) + t
    ppmm = float(np.clip(1.0 / float(view.mm_per_px_at(centre)), 1.0, 12.0))
    tex, org, scale = board_texture(board, ppmm, margin_mm)
    mx = np.where(on, org[0] + bx * np.float32(scale), -1.0).astype(np.float32)
    my = np.where(on, org[1] + by * np.float32(scale), -1.0).astype(np.float32)
    grey = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderValue=255)
    # a ray going along the board's +z meets the printed side (it faces −z); the others see the back
    grey[e[2] <= 0] = _BACK_GREY
    paper = cv2.merge([cv2.convertScaleAbs(grey, alpha=float(g)) for g in _PAPER_GAIN])
    out = np.empty((h, w, 3), np.uint8)
    out[:] = _WATER_BGR
    cv2.copyTo(paper, on.astype(np.uint8), out)
    return out


__all__ = ["board_pose_matrix", "render_board"]
