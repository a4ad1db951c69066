"""The simulated camera filming the ChArUco board: OpenCV's detector finds its corners where the views'
camera models put them, through every model and mirror flip."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.board_render import render_board
from vision.calib import Calibration, load_calib
from vision.charuco import BoardSpec, board_texture, default_board

ROOT = "examples/calib/"


def _facing_pose(view, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A board pose (rvec, tvec, R) whose printed side faces ``view``, tilted at random, centred near the
    hand's mid-height."""
    spec = BoardSpec()
    r0 = np.stack([view.u_vec, view.v_vec, view.look], axis=1)  # board x, y along the view's u, v
    tilt, _ = cv2.Rodrigues(rng.normal(0.0, 0.3, 3))
    r = r0 @ tilt
    half = np.array([spec.size_mm[0] / 2, spec.size_mm[1] / 2, 0.0])
    t = np.array([0.0, 0.0, 55.0]) + rng.normal(0.0, 8.0, 3) - r @ half
    rvec, _ = cv2.Rodrigues(r)
    return rvec.ravel(), t, r


@pytest.mark.parametrize("calib_file", ["sim_pinhole.toml", "sim.toml"])
def test_board_corners_are_detected_where_the_model_projects_them(calib_file):
    calib = load_calib(ROOT + calib_file)
    board = default_board()
    detector = cv2.aruco.CharucoDetector(board)
    corners = board.getChessboardCorners()
    rng = np.random.default_rng(1)
    for name in ("left", "back"):  # a horizontal flip and none
        view = calib.views[name]
        rvec, tvec, r = _facing_pose(view, rng)
        image = render_board(calib, board, rvec, tvec)
        assert image.shape == (calib.height, calib.width, 3) and image.dtype == np.uint8
        found, ids, _, _ = detector.detectBoard(np.ascontiguousarray(view.crop(image)))
        assert ids is not None and len(ids) >= 16, name  # of 24 inner corners
        truth = view.project(corners[ids.ravel()] @ r.T + tvec)
        err = np.linalg.norm(found.reshape(-1, 2) - truth, axis=1)
        assert np.median(err) < 0.2 and err.max() < 0.6, (name, err)


def test_the_back_of_the_board_shows_no_markers():
    calib = load_calib(ROOT + "sim_pinhole.toml")
    board = default_board()
    view = calib.views["top"]
    _, tvec, r = _facing_pose(view, np.random.default_rng(2))
    flipped, _ = cv2.Rodrigues(r @ np.diag([1.0, -1.0, -1.0]))  # turned over about its x axis
    image = render_board(calib, board, flipped.ravel(), tvec + r @ np.array([0.0, 80.0, 0.0]))
    crop = np.ascontiguousarray(view.crop(image))
    _, ids, _, marker_ids = cv2.aruco.CharucoDetector(board).detectBoard(crop)
    assert ids is None and (marker_ids is None or len(marker_ids) == 0)
    assert (crop != crop[0, 0]).any()  # but the board is there


def test_texture_scale_and_origin_put_squares_where_the_board_has_them():
    board = default_board()
    tex, origin, scale = board_texture(board, 5.0)
    spec = BoardSpec()
    # the first square (black, OpenCV's first) centred at (½, ½) squares; the margin white
    x, y = (np.array([0.5, 0.5]) * spec.square_mm) * scale + origin
    assert tex[round(y), round(x)] < 30
    assert tex[1, 1] == 255
    assert tex.shape[1] == pytest.approx((spec.size_mm[0] + 2 * spec.margin_mm) * scale, abs=2)


def test_a_view_outside_any_pose_still_gets_water():
    calib: Calibration = load_calib(ROOT + "sim.toml")
    image = render_board(calib, default_board(), np.zeros(3), np.array([5000.0, 0.0, 0.0]))
    for view in calib.views.values():
        crop = view.crop(image)
        assert (crop == crop[0, 0]).all()
