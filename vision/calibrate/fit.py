"""The whole calibration: board frames in, a camera and every view's pose out (in the hand frame when a
frame of the hand at rest registers it, else in the first board frame's), with the per-view report.

Gauge: the bundle adjustment holds the board pose of the first frame in which the board was found fixed
(its world is that board's frame); the hand registration then moves every view into the hand frame.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from kinematics import FINGERS, HandConfig, HandModel
from kinematics.workspace import WorkspaceDatabase
from vision.calib import Calibration
from vision.calibrate.bundle import BundleResult, adjust, build_problem, pack
from vision.calibrate.errors import CalibrateError
from vision.calibrate.initial import initial_camera, initial_poses
from vision.calibrate.observe import BoardFinder, BoardObservation
from vision.calibrate.register import Registration, kabsch, register, triangulate_tips
from vision.calibrate.report import ViewReport, view_reports
from vision.camera_model import PinholeCamera, PinholeView


@dataclass
class RigFit:
    """The calibration's result: ``camera``, ``poses[view] = (rvec, tvec)`` (``frame`` → virtual camera),
    ``frame`` ``"hand"`` or ``"board"``, the per-view ``reports``, the ``registration`` when made, the
    frames read and used, and the seconds each stage took."""

    camera: PinholeCamera
    poses: dict[str, tuple[np.ndarray, np.ndarray]]
    frame: str
    reports: list[ViewReport]
    bundle: BundleResult
    frames_read: int
    frames_used: int
    registration: Registration | None = None
    seconds: dict[str, float] = field(default_factory=dict)

    def views(self, base: Calibration) -> dict[str, PinholeView]:
        """The calibrated views, with ``base``'s regions and flips."""
        return {
            n: PinholeView(n, base.views[n].region, base.views[n].flip, self.camera, tuple(r), tuple(t))  # type: ignore[arg-type]
            for n, (r, t) in self.poses.items()
        }


def observe(
    frames: Iterable[tuple[int, np.ndarray]], base: Calibration, board: cv2.aruco.CharucoBoard
) -> tuple[list[BoardObservation], int]:
    """The board's corners in every view of every frame ``(index, image)``, and the number of frames."""
    finder = BoardFinder(board)
    out: list[BoardObservation] = []
    n = 0
    for index, image in frames:
        out += finder.find(image, base.views, index)
        n += 1
    return out, n


def fit_rig(
    observations: list[BoardObservation],
    frames_read: int,
    base: Calibration,
    board: cv2.aruco.CharucoBoard,
    use_prior: bool = True,
) -> RigFit:
    """The camera and views' poses from board detections; the camera of ``base`` starts the adjustment
    when it has one (and ``use_prior``), else a camera guessed from the board's homographies."""
    t0 = time.perf_counter()
    if not observations:
        raise CalibrateError(
            "the board was found in no view of any frame: check the regions and flips of --views-from, "
            "and that the frames show the board of `softhand calibrate board`"
        )
    size = (base.width, base.height)
    camera = base.camera if (use_prior and base.camera is not None) else None
    camera = camera or initial_camera(observations, base.views, board, size)
    poses = initial_poses(observations, base.views, camera, board)
    missing = [n for n in base.views if n not in poses.views]
    if missing:
        raise CalibrateError(
            f"view(s) {', '.join(missing)}: the board was never seen there together with another view's "
            "sighting; film frames where it shows in these views and a neighbour at once"
        )
    points = np.asarray(board.getChessboardCorners(), dtype=float).reshape(-1, 3)
    problem = build_problem(observations, base.views, poses, points)
    result = adjust(problem, pack(camera, poses, problem))
    fit = RigFit(
        result.camera,
        dict(result.views),
        "board",
        view_reports(result, base.views, observations),
        result,
        frames_read,
        len(problem.frame_ids),
    )
    fit.seconds["adjust"] = time.perf_counter() - t0
    return fit


def rest_tips(model: HandModel | None = None) -> np.ndarray:
    """Where the model puts the fingertip balls' centres (6, 3) mm, hand frame, all fingers straight."""
    return (model or HandModel()).forward(HandConfig.zeros()).tips


#: passes of the hand registration through the whole reconstruction (:func:`register_hand`)
REFINE_PASSES = 2


def register_hand(fit: RigFit, base: Calibration, image: np.ndarray, refine: int = REFINE_PASSES) -> RigFit:
    """``fit`` moved into the hand frame from a frame of the hand at rest ``image`` (composite, BGR): the
    fingertips the colour detector finds (with ``base``'s regions and marker colour) are triangulated through
    the calibrated views and fitted to :func:`rest_tips`; then ``refine`` times, the frame is reconstructed
    through the registered calibration and its tips fitted again.

    Why the second step: the detector's first fits are each blob's own circle, and at rest the fingers
    stand under their balls, so the side views see caps whose centres lie off the balls' (0.39 mm RMS of
    registration on the simulated rig, 0.35–0.73 px of error in every view's projection of a fingertip).
    The reconstruction fits each ball by the outline the calibration projects and places it on the views'
    rays; it needs a calibration in the hand frame (its reachability check), which the first step gives."""
    from vision.detect import ColourDetector  # the detector's numba kernels only when registering

    t0 = time.perf_counter()
    base.check_frame(image, "hand rest frame")
    det = ColourDetector(body_masks=False).detect(image, base)
    tips = {
        n: np.array([t.uv for t in v.tips]).reshape(-1, 2) for n, v in det.views.items() if n in fit.poses
    }
    points = triangulate_tips(fit.views(base), tips)
    reg = register(points, rest_tips(), list(FINGERS))
    board = dict(fit.poses)
    fit.poses, fit.frame, fit.registration = _in_hand_frame(board, reg), "hand", reg
    if refine:
        from vision.store import load_workspace  # lazy: the whole pipeline only for a registration

        model = HandModel()
        database = load_workspace(model)[0]
    for _ in range(refine):
        better = _reconstructed_registration(fit, base, image, reg, model, database)
        if better is None or better.rms_mm >= reg.rms_mm:
            break
        reg = better
        fit.poses, fit.registration = _in_hand_frame(board, reg), reg
    fit.seconds["register"] = time.perf_counter() - t0
    return fit


def _in_hand_frame(poses: dict, reg: Registration) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Views' ``poses`` (rvec, tvec: world → camera) as poses from the hand frame (``reg``: world → hand)."""
    out = {}
    for n, (rvec, tvec) in poses.items():
        r = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0] @ reg.rotation.T
        out[n] = (cv2.Rodrigues(r)[0].ravel(), np.asarray(tvec, float) - r @ reg.translation)
    return out


def _reconstructed_registration(
    fit: RigFit,
    base: Calibration,
    image: np.ndarray,
    reg: Registration,
    model: HandModel,
    database: WorkspaceDatabase,
) -> Registration | None:
    """``reg`` corrected by the tips the reconstruction (``model`` and its workspace ``database``) finds in
    ``image`` through ``fit`` (in the hand frame of ``reg``) fitted to the rest tips; None when it finds
    fewer than three."""
    from vision.reconstruct import Reconstructor  # lazy: the whole pipeline only for a registration

    calib = replace(base, views=fit.views(base), camera=fit.camera)
    found = Reconstructor(calib, model, database).reconstruct(image).tips_mm
    ok = np.isfinite(found).all(axis=1)
    if ok.sum() < 3:
        return None
    rest = rest_tips(model)
    r, t = kabsch(found[ok], rest[ok])
    moved = found[ok] @ r.T + t
    rms = float(np.sqrt(np.mean(np.sum((moved - rest[ok]) ** 2, axis=1))))
    fingers = [FINGERS[i] for i in np.flatnonzero(ok)]
    return Registration(r @ reg.rotation, r @ reg.translation + t, rms, fingers, moved)


__all__ = ["RigFit", "fit_rig", "observe", "register_hand", "rest_tips"]
