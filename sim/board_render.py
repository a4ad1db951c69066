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
    """A point (h·w, 3) and unit direction (h·w, 3) of the ray of every pixel of a view, row by row (hand
    frame, mm), kept per view: undoing the lens distortion of every pixel is most of a frame's time."""
    w, h = view.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return view.rays(np.stack([u.ravel(), v.ravel()], axis=1))


def _render_view(
    view: View, board: cv2.aruco.CharucoBoard, rot: np.ndarray, t: np.ndarray, margin_mm: float
) -> np.ndarray:
    """One view (h, w, 3) uint8 in flipped-view pixels."""
    w, h = view.size
    origins, dirs = _pixel_rays(view)
    normal = rot[:, 2]
    denom = dirs @ normal
    grazing = np.abs(denom) < 1e-9  # rays along the board's plane never meet it
    s = np.where(grazing, np.nan, (t - origins) @ normal / np.where(grazing, 1.0, denom))
    hit = origins + np.nan_to_num(s)[:, None] * dirs
    # a pinhole camera sees only what is in front of it; an orthographic view's ray points lie on a plane
    # through the hand's origin, and the board may be on either side of it
    ahead = np.isfinite(s) & ((s > 0) if view.model == "pinhole" else True)
    b = (hit - t) @ rot  # board-frame coordinates (N, 3), z ≈ 0
    cols, rows = board.getChessboardSize()
    square = float(board.getSquareLength())
    bx, by = b[:, 0], b[:, 1]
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
    mx = (org[0] + bx * scale).astype(np.float32).reshape(h, w)
    my = (org[1] + by * scale).astype(np.float32).reshape(h, w)
    grey = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderValue=255)
    # a ray going along the board's +z meets the printed side (it faces −z); the others see the back
    front = (denom > 0).reshape(h, w)
    grey = np.where(front, grey, _BACK_GREY).astype(float)
    out = np.empty((h, w, 3), np.uint8)
    out[:] = _WATER_BGR
    paper = np.clip(grey[..., None] * _PAPER_GAIN, 0, 255).astype(np.uint8)
    mask = on.reshape(h, w)
    out[mask] = paper[mask]
    return out


__all__ = ["board_pose_matrix", "render_board"]
