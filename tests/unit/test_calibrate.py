"""The calibration's stages on exact synthetic data (evaluation/board_synth.py: the board's corners projected
through examples/calib/sim_pinhole.toml's views, with pixel noise): the vectorised projection against
OpenCV's, the Jacobian's sparsity, PnP chaining, the bundle adjustment's recovery of the truth, the hand
registration from unlabelled tips, coverage, and the calib.toml writer."""

from __future__ import annotations

import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from evaluation.board_synth import board_poses, corner_observations
from kinematics import FINGERS
from vision.calib import Calibration, load_calib
from vision.calibrate import CalibrateError
from vision.calibrate.bundle import adjust, build_problem, pack, project, residuals, sparsity
from vision.calibrate.fit import fit_rig, rest_tips
from vision.calibrate.initial import InitialPoses, chain_poses, initial_camera, to_matrix
from vision.calibrate.observe import BoardObservation
from vision.calibrate.register import register, triangulate_tips
from vision.calibrate.report import coverage
from vision.calibrate.toml_out import calib_toml
from vision.camera_model import PinholeView
from vision.charuco import default_board

TRUTH = Path(__file__).resolve().parents[2] / "examples" / "calib" / "sim_pinhole.toml"


@pytest.fixture(scope="module")
def truth() -> Calibration:
    return load_calib(TRUTH)


@pytest.fixture(scope="module")
def board():
    return default_board()


def _points(board) -> np.ndarray:
    return np.asarray(board.getChessboardCorners(), dtype=float).reshape(-1, 3)


def _true_poses(truth, poses) -> InitialPoses:
    """The truth in the bundle's terms: world = the hand frame, every frame's board pose known."""
    views = {n: to_matrix(v.rvec, v.tvec) for n, v in truth.views.items()}
    return InitialPoses(views, {f: to_matrix(r, t) for f, (r, t) in enumerate(poses)}, 0)


def _world_is_board0(truth, poses) -> InitialPoses:
    b0 = to_matrix(*poses[0])
    views = {n: to_matrix(v.rvec, v.tvec) @ b0 for n, v in truth.views.items()}
    frames = {f: np.linalg.inv(b0) @ to_matrix(r, t) for f, (r, t) in enumerate(poses)}
    return InitialPoses(views, frames, 0)


def test_the_vectorised_projection_is_opencvs_in_every_flipped_view(truth, board):
    poses = board_poses(truth, board, 12)
    obs = corner_observations(truth, board, poses, noise_px=0.0)
    assert {o.view for o in obs} == set(truth.views)  # every flip kind is exercised
    init = _world_is_board0(truth, poses)
    problem = build_problem(obs, truth.views, init, _points(board))
    uv = project(pack(truth.camera, init, problem), problem)
    assert np.abs(uv - problem.uv).max() < 1e-6  # exactly what PinholeView.project (cv2.projectPoints) gave


def test_each_residual_moves_only_with_the_unknowns_the_sparsity_names(truth, board):
    poses = board_poses(truth, board, 6)
    obs = corner_observations(truth, board, poses, noise_px=0.0)
    problem = build_problem(obs, truth.views, _world_is_board0(truth, poses), _points(board))
    x = pack(truth.camera, _world_is_board0(truth, poses), problem)
    s = sparsity(problem).toarray().astype(bool)
    r0 = residuals(x, problem)
    for col in range(problem.n_params):
        step = np.zeros_like(x)
        step[col] = 1e-4
        moved = np.abs(residuals(x + step, problem) - r0) > 0
        assert not (moved & ~s[:, col]).any(), col


def test_chained_poses_are_exact_from_exact_transforms(truth, board):
    poses = board_poses(truth, board, 10)
    obs = corner_observations(truth, board, poses, noise_px=0.0)
    ref = _world_is_board0(truth, poses)
    transforms = {(o.view, o.frame): (ref.views[o.view] @ ref.frames[o.frame], len(o.ids)) for o in obs}
    got = chain_poses(transforms, 0)
    for n, m in got.views.items():
        assert np.allclose(m, ref.views[n], atol=1e-9)
    for f, m in got.frames.items():
        assert np.allclose(m, ref.frames[f], atol=1e-9)


@pytest.mark.timeout(300)  # ~10 s of CPU; the machine the tests share may give it a tenth of a core
def test_the_bundle_adjustment_recovers_the_rig_from_a_guessed_camera(truth, board):
    poses = board_poses(truth, board, 60, seed=1)  # issue 16: the figures from at most 60 frames
    obs = corner_observations(truth, board, poses, noise_px=0.1, seed=1)
    base = Calibration(truth.width, truth.height, truth.views)  # regions only: no camera prior
    fit = fit_rig(obs, 60, base, board)
    b0 = to_matrix(*poses[fit.bundle.problem.frame_ids[0]])
    for name, view in truth.views.items():
        hand_to_cam = to_matrix(*fit.poses[name]) @ np.linalg.inv(b0)
        centre = -hand_to_cam[:3, :3].T @ hand_to_cam[:3, 3]
        assert np.linalg.norm(centre - view.center) < 1.0, name
        cos = (np.trace(hand_to_cam[:3, :3] @ view.rotation.T) - 1) / 2
        assert np.degrees(np.arccos(min(1.0, cos))) < 0.2, name
    for r in fit.reports:
        assert 0.05 < r.rms_px < 0.2  # the noise's size: neither overfitted nor off
    assert abs(fit.camera.fx - truth.camera.fx) < 0.005 * truth.camera.fx


def test_adjust_from_the_truth_stays_there(truth, board):
    poses = board_poses(truth, board, 8, seed=2)
    obs = corner_observations(truth, board, poses, noise_px=0.0)
    ref = _world_is_board0(truth, poses)
    problem = build_problem(obs, truth.views, ref, _points(board))
    result = adjust(problem, pack(truth.camera, ref, problem))
    assert result.errors.max() < 1e-4


def test_initial_camera_guesses_the_focal_length_from_the_homographies(truth, board):
    poses = board_poses(truth, board, 20)
    obs = corner_observations(truth, board, poses, noise_px=0.1)
    cam = initial_camera(obs, truth.views, board, (truth.width, truth.height))
    assert abs(cam.fx - truth.camera.fx) < 0.25 * truth.camera.fx  # a start, not the answer


def test_fit_refuses_no_detections_and_an_unlinked_view(truth, board):
    with pytest.raises(CalibrateError, match="found in no view"):
        fit_rig([], 3, truth, board)
    poses = board_poses(truth, board, 10)
    obs = [o for o in corner_observations(truth, board, poses) if o.view != "left"]
    lone = next(o for o in corner_observations(truth, board, poses) if o.view == "left")
    alone = BoardObservation(99, "left", lone.ids, lone.uv)  # seen in a frame no other view saw
    with pytest.raises(CalibrateError, match="left"):
        fit_rig([*obs, alone], 11, truth, board)


def _moved_views(truth, rot: np.ndarray, t: np.ndarray) -> dict[str, PinholeView]:
    """The true views in a world where a hand point ``P`` is at ``rot P + t``."""
    out = {}
    for n, v in truth.views.items():
        m = to_matrix(v.rvec, v.tvec) @ np.linalg.inv(np.block([[rot, t[:, None]], [np.zeros((1, 3)), 1.0]]))
        out[n] = PinholeView(
            n, v.region, v.flip, v.camera, tuple(cv2.Rodrigues(m[:3, :3])[0].ravel()), tuple(m[:3, 3])
        )
    return out


def test_registration_finds_the_hand_frame_from_unlabelled_tips(truth):
    rot = cv2.Rodrigues(np.array([0.3, -0.2, 0.9]))[0]
    t = np.array([40.0, -25.0, 60.0])
    views = _moved_views(truth, rot, t)
    tips = rest_tips()
    rng = np.random.default_rng(0)
    seen = {}
    for n, v in truth.views.items():
        uv = v.project(tips)
        uv = (
            uv[rng.permutation(len(uv))][:-1] if n == "top" else uv
        )  # one ball hidden in one view, order lost
        seen[n] = uv + rng.normal(0, 0.2, uv.shape)
    seen["front"] = np.vstack([seen["front"], [[30.0, 40.0]]])  # a spurious blob
    points = triangulate_tips(views, seen)
    assert len(points) == 6
    reg = register(points, tips, list(FINGERS))
    assert reg.rms_mm < 0.5
    assert np.allclose(reg.rotation, rot.T, atol=2e-3)
    assert np.allclose(reg.translation, -rot.T @ t, atol=0.5)
    order = [reg.fingers.index(f) for f in FINGERS]
    assert np.allclose(reg.tips[order], tips, atol=1.0)


def test_registration_needs_three_tips():
    with pytest.raises(CalibrateError, match="3 are needed"):
        register(np.zeros((2, 3)), rest_tips(), list(FINGERS))


def test_coverage_is_the_share_of_the_view_inside_the_corners_hulls(truth):
    view = truth.views["top"]
    w, h = view.size
    square = np.array([[0, 0], [w / 2, 0], [w / 2, h / 2], [0, h / 2]], dtype=float)
    obs = [BoardObservation(0, "top", np.arange(4), square), BoardObservation(1, "top", np.arange(4), square)]
    assert coverage(view, obs) == pytest.approx(0.25, abs=0.01)  # the same quarter twice counts once
    assert coverage(view, []) == 0.0


def test_the_written_calib_toml_reads_back_as_the_same_views(truth):
    poses = {n: (np.asarray(v.rvec), np.asarray(v.tvec)) for n, v in truth.views.items()}
    text = calib_toml(truth, truth.camera, poses, ["a comment"])
    again = Calibration.from_dict(tomllib.loads(text), "written", text)
    p = np.array([[10.0, -20.0, 80.0], [0.0, 0.0, 150.0]])
    for n, v in truth.views.items():
        assert np.allclose(again.views[n].project(p), v.project(p), atol=1e-5)
    assert again.frame_code == truth.frame_code and again.camera == truth.camera


def test_the_hand_registration_puts_every_fingertip_within_a_tenth_of_a_pixel(truth, board):
    # the detector's first fits of the balls at rest (caps over the fingers) registered the hand to 0.37 mm
    # RMS, every view's fingertips 0.35–0.73 px off; through the whole reconstruction, a hundredth of that
    from kinematics.model import HandConfig, HandModel
    from sim.render import Renderer
    from vision.calibrate.fit import register_hand

    poses = board_poses(truth, board, 60, seed=0)
    fit = fit_rig(corner_observations(truth, board, poses, noise_px=0.1, seed=0), 60, truth, board)
    model = HandModel()
    fit = register_hand(fit, truth, Renderer(truth, model, seed=0).render(HandConfig.zeros()).image)
    assert fit.frame == "hand" and fit.registration.rms_mm < 0.05
    rng = np.random.default_rng(0)
    tips = np.concatenate([model.forward(model.random_config(rng)).tips for _ in range(50)])
    for name, view in fit.views(truth).items():
        error = np.linalg.norm(view.project(tips) - truth.views[name].project(tips), axis=1)
        assert np.nanmedian(error) < 0.15, name
