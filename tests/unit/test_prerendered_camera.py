"""The benchmark's prerendered camera: frames of a moving hand, each with its own frame code, in order."""

from __future__ import annotations

import cv2
import numpy as np

from benchmarks.prerendered_camera import KEYFRAME_EVERY, PrerenderedCamera, render_frames
from vision.calib import sim_calib
from vision.framecode import read_frame_code


def test_frames_carry_their_codes_and_the_hand_moves_between_them() -> None:
    frames = render_frames(KEYFRAME_EVERY + 2, seed=3)
    calib = sim_calib()
    codes = [
        read_frame_code(cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR), calib.frame_code)
        for _, _, j in frames
    ]
    assert codes == list(range(len(frames)))
    thetas = [a["F1_theta_deg"] for a, _, _ in frames]
    assert len(set(np.round(thetas, 6))) == len(frames)  # every frame a new pose
    assert all(t.shape == (6, 3) for _, t, _ in frames)


def test_the_camera_serves_them_in_turn_with_their_truth() -> None:
    frames = render_frames(3, seed=1)
    camera = PrerenderedCamera(frames, fps=30.0, port=0)
    for k in range(4):
        camera._render_one()
        assert camera.truth(k)["angles_deg"] == frames[k % 3][0]
    assert camera.wait_frame(2, 0.0)[1] == frames[0][2]  # frame 3 is the first frame again
