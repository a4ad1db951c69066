"""Synthetic board data for the calibration (its tests, and `eval-vision --refraction`'s calibration through the
tank wall): board poses around the hand that two views or more
see from the printed side, and the corners' exact pixels through a calibration's pinhole views (plus noise).

Board frame as :mod:`vision.charuco` (OpenCV's): the printed side faces −z, so a view sees it when the
board's +z points away from that view's camera.
"""

from __future__ import annotations

import cv2
import numpy as np

from vision.calib import Calibration
from vision.calibrate.observe import BoardObservation

#: Where the board is held: around the hand's centre, mm (hand frame).
CENTRE_MM = np.array([0.0, 0.0, 55.0])


def _rotation_with_z(z: np.ndarray, spin: float) -> np.ndarray:
    z = z / np.linalg.norm(z)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z], axis=1)
    c, s = np.cos(spin), np.sin(spin)
    return r @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def board_poses(
    calib: Calibration, board: cv2.aruco.CharucoBoard, n: int, seed: int = 0, spread_mm: float = 25.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (rvec, tvec: board → hand frame) that face two views at once, centred near
    :data:`CENTRE_MM`; the views are taken in turn so that each pair of neighbours is filmed."""
    rng = np.random.default_rng(seed)
    names = list(calib.views)
    looks = {k: v.look for k, v in calib.views.items()}
    top = "top" if "top" in looks else names[0]
    half = np.asarray(board.getChessboardCorners(), dtype=float).reshape(-1, 3).mean(axis=0)
    out = []
    for i in range(n):
        side = [m for m in names if m != top][i % (len(names) - 1)]
        w = rng.uniform(0.3, 0.7)
        z = w * looks[side] + (1 - w) * looks[top] + rng.normal(0.0, 0.15, 3)
        r = _rotation_with_z(z, rng.uniform(0, 2 * np.pi))
        centre = CENTRE_MM + rng.normal(0.0, spread_mm, 3)
        t = centre - r @ half
        out.append((cv2.Rodrigues(r)[0].ravel(), t))
    return out


def corner_observations(
    calib: Calibration,
    board: cv2.aruco.CharucoBoard,
    poses: list[tuple[np.ndarray, np.ndarray]],
    noise_px: float = 0.1,
    seed: int = 0,
    min_corners: int = 6,
) -> list[BoardObservation]:
    """The corners each pinhole view sees of each pose: inside the view, the printed side toward it, with
    Gaussian pixel noise ``noise_px``."""
    rng = np.random.default_rng(seed)
    pts = np.asarray(board.getChessboardCorners(), dtype=float).reshape(-1, 3)
    out = []
    for f, (rvec, tvec) in enumerate(poses):
        r = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]
        hand = pts @ r.T + tvec
        for name, view in calib.views.items():
            to_board = hand.mean(axis=0) - view.center
            if r[:, 2] @ to_board / np.linalg.norm(to_board) < 0.25:  # edge-on or its back toward the view
                continue
            uv = view.project(hand)
            w, h = view.size
            inside = np.all((uv > 2) & (uv < np.array([w - 3, h - 3])), axis=1)
            if inside.sum() < min_corners:
                continue
            ids = np.flatnonzero(inside)
            out.append(BoardObservation(f, name, ids, uv[ids] + rng.normal(0.0, noise_px, (len(ids), 2))))
    return out


__all__ = ["CENTRE_MM", "board_poses", "corner_observations"]
