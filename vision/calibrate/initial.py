"""A first guess for the bundle adjustment: the camera matrix, and every view's and frame's pose by PnP.

Frames: *world* is the board's frame in the gauge frame (the first frame with a detection); a view's pose
``V`` (4, 4) takes world points to its virtual camera, a frame's board pose ``B`` (4, 4) takes board points
to world, so a corner ``P`` of frame ``f`` is at ``V_v B_f P`` in view ``v``'s camera. PnP on each
detection gives ``T_vf = V_v B_f``; the poses follow by walking the graph of views and frames outward from
the gauge frame (a view through a frame it shares with a known view, and so on). Millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vision.calibrate.errors import CalibrateError
from vision.calibrate.observe import BoardObservation
from vision.camera_model import PinholeCamera, view_intrinsics
from vision.view_region import ViewRegion


@dataclass
class InitialPoses:
    """Views' poses ``views[name]`` (world → camera) and frames' ``frames[index]`` (board → world), (4, 4)
    each; ``gauge`` is the frame whose board pose is the identity."""

    views: dict[str, np.ndarray]
    frames: dict[int, np.ndarray]
    gauge: int


def _board_points(board: cv2.aruco.CharucoBoard, ids: np.ndarray) -> np.ndarray:
    return np.asarray(board.getChessboardCorners(), dtype=float).reshape(-1, 3)[ids]


def initial_camera(
    observations: list[BoardObservation],
    views: dict[str, ViewRegion],
    board: cv2.aruco.CharucoBoard,
    size: tuple[int, int],
) -> PinholeCamera:
    """The camera without a prior: the focal length OpenCV's ``initCameraMatrix2D`` finds from the board's
    homographies (the median over views), the principal point at the frame's centre, no distortion."""
    focals = []
    for name, view in views.items():
        mine = [o for o in observations if o.view == name]
        if len(mine) < 3:
            continue
        obj = [_board_points(board, o.ids).astype(np.float32) for o in mine]
        img = [o.uv.astype(np.float32).reshape(-1, 1, 2) for o in mine]
        k = cv2.initCameraMatrix2D(obj, img, view.size)
        focals.append(0.5 * (k[0, 0] + k[1, 1]))
    if not focals:
        raise CalibrateError(
            "no view saw the board in 3 frames or more: film the board in more frames (docs/calibrate.md)"
        )
    f = float(np.median(focals))
    return PinholeCamera(f, f, (size[0] - 1) / 2, (size[1] - 1) / 2)


def pnp(
    obs: BoardObservation, view: ViewRegion, camera: PinholeCamera, board: cv2.aruco.CharucoBoard
) -> np.ndarray:
    """The board → view camera transform (4, 4) of one detection (IPPE, OpenCV's planar PnP)."""
    k, dist = view_intrinsics(camera, view.region, view.flip)
    ok, rvec, tvec = cv2.solvePnP(_board_points(board, obs.ids), obs.uv, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:  # pragma: no cover - IPPE solves any 4 or more points on a plane
        raise CalibrateError(f"frame {obs.frame}, view {obs.view}: PnP failed on the board's corners")
    return to_matrix(rvec.ravel(), tvec.ravel())


def to_matrix(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """The (4, 4) rigid transform of a Rodrigues vector (3,) and translation (3,)."""
    m = np.eye(4)
    m[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))[0]
    m[:3, 3] = tvec
    return m


def chain_poses(transforms: dict[tuple[str, int], tuple[np.ndarray, int]], gauge: int) -> InitialPoses:
    """Views' and frames' poses from per-detection transforms ``{(view, frame): (T_vf, n_corners)}``,
    walking outward from ``gauge``; each new pose comes from the detection with the most corners that links
    it to a known one. Views and frames the walk cannot reach are left out."""
    views: dict[str, np.ndarray] = {}
    frames: dict[int, np.ndarray] = {gauge: np.eye(4)}
    grew = True
    while grew:
        grew = False
        best: dict[str, tuple[int, np.ndarray]] = {}
        for (v, f), (t, n) in transforms.items():
            if v not in views and f in frames and n > best.get(v, (-1, None))[0]:
                best[v] = (n, t @ np.linalg.inv(frames[f]))
        for v, (_, pose) in best.items():
            views[v] = pose
            grew = True
        best_f: dict[int, tuple[int, np.ndarray]] = {}
        for (v, f), (t, n) in transforms.items():
            if f not in frames and v in views and n > best_f.get(f, (-1, None))[0]:
                best_f[f] = (n, np.linalg.inv(views[v]) @ t)
        for f, (_, pose) in best_f.items():
            frames[f] = pose
            grew = True
    return InitialPoses(views, frames, gauge)


def initial_poses(
    observations: list[BoardObservation],
    views: dict[str, ViewRegion],
    camera: PinholeCamera,
    board: cv2.aruco.CharucoBoard,
) -> InitialPoses:
    """Every view's and frame's first pose; the gauge is the first frame in which the board was found."""
    if not observations:
        raise CalibrateError("the board was found in no view of any frame: check --views-from's regions")
    transforms = {(o.view, o.frame): (pnp(o, views[o.view], camera, board), len(o.ids)) for o in observations}
    return chain_poses(transforms, min(o.frame for o in observations))


__all__ = ["InitialPoses", "chain_poses", "initial_camera", "initial_poses", "pnp", "to_matrix"]
