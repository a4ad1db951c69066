"""``eval-vision --refraction``: the simulated rig filmed through a flat tank wall, and the pinhole calibration a
lab would have of it.

The frames are drawn through the rig's true pinhole views set up behind the wall (:mod:`vision.refraction`:
each camera moved back until the hand shows at its size without the wall, as a lab would place it). A
lab does not know its wall's optics: it calibrates through it. :func:`calibrate_through` does what
`softhand calibrate` does on the frames of a ChArUco board held in the tank: the board's corners, projected
through the wall at ``frames`` poses around the hand (:mod:`evaluation.board_synth`, with 0.1 px of
noise: a corner detector's), are fitted by the calibration's bundle adjustment
(:func:`vision.calibrate.fit.fit_rig`, starting from the rig's camera without the wall), then registered
to the hand frame from a frame of the hand at rest drawn through the wall
(:func:`vision.calibrate.fit.register_hand`). The pinhole model takes up what it can of the refraction
(a longer focal length, more barrel, each view's camera nearer); what is left is in its reprojection
error and in the reconstruction's figures, printed beside the plain pinhole calibration's (the wall
ignored).
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from typing import Any

from evaluation.board_synth import board_poses, corner_observations
from kinematics.model import HandConfig, HandModel
from sim.render import Renderer
from vision.calib import Calibration
from vision.calibrate.fit import fit_rig, register_hand
from vision.calibrate.toml_out import calib_toml
from vision.charuco import default_board
from vision.refraction import FlatWall, through_wall

#: the simulated rig's wall: 150 mm in front of the camera, square to it, water behind
SIM_WALL = FlatWall()
#: board frames of the calibration through the wall (issue 16: a calibration from at most 60)
BOARD_FRAMES = 60


def calibrate_through(
    dry: Calibration, wall: FlatWall = SIM_WALL, frames: int = BOARD_FRAMES, seed: int = 0
) -> tuple[Calibration, Calibration, dict[str, Any]]:
    """``dry`` (a pinhole calibration) set up behind ``wall``, the pinhole calibration fitted through it,
        and the fit's figures: the wall (``distance_mm``, ``tilt_deg``, ``index``), the board frames used, the camera
    found, per view the reprojection RMS and max (px)."""
    wet = through_wall(dry, wall)
    board = default_board()
    poses = board_poses(wet, board, frames, seed=seed)
    observations = corner_observations(wet, board, poses, noise_px=0.1, seed=seed)
    fit = fit_rig(observations, frames, dry, board)
    rest = Renderer(wet, HandModel(), seed=seed).render(HandConfig.zeros()).image
    fit = register_hand(fit, dry, rest)
    text = calib_toml(dry, fit.camera, fit.poses, ["calibrated through the simulated tank wall"])
    source = f"the pinhole calibration through a {wall.distance_mm:g} mm wall"
    calibrated = replace(Calibration.from_dict(tomllib.loads(text), source, text), extra=dict(dry.extra))
    cam = fit.camera
    figures = {
        "distance_mm": wall.distance_mm,
        "tilt_deg": wall.tilt_deg,
        "index": wall.index,
        "board_frames": fit.frames_used,
        "camera": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "dist": list(cam.dist)},
        "reprojection_px": {r.view: {"rms": r.rms_px, "max": r.max_px} for r in fit.reports},
    }
    return wet, calibrated, figures


__all__ = ["BOARD_FRAMES", "SIM_WALL", "calibrate_through"]
