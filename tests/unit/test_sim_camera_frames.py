"""The simulated camera draws a pose once: frames of a still hand are that drawing with their own index."""

from __future__ import annotations

import cv2
import numpy as np

from kinematics import HandModel
from sim.camera import SimCamera
from vision.framecode import read_frame_code


def test_a_still_pose_is_drawn_once_and_each_frame_keeps_its_own_index() -> None:
    model = HandModel()
    rng = np.random.default_rng(4)
    poses = [model.random_config(rng), model.random_config(rng)]
    current = [poses[0]]
    cam = SimCamera(lambda: (0, current[0]), model=model)
    drawn = []
    render = cam.renderer.render
    cam.renderer.render = lambda config, **kw: drawn.append(config) or render(config, **kw)  # type: ignore[method-assign]
    frames = []
    for k in range(4):
        if k == 2:
            current[0] = poses[1]  # the hand moves
        cam._render_one()
        got = cam.wait_frame(k - 1, 0.0)
        assert got is not None
        frames.append(cv2.imdecode(np.frombuffer(got[1], np.uint8), cv2.IMREAD_COLOR))
    assert len(drawn) == 2, "one drawing per pose"
    assert [read_frame_code(f, cam.calib.frame_code) for f in frames] == [0, 1, 2, 3]
    # outside the strip, frames of one pose are the same picture (to the JPEG's own rounding)
    _, y, _, h = cam.calib.frame_code.region
    a, b, c = (f.astype(int) for f in frames[:3])
    for f in (a, b, c):
        f[max(0, y - 8) : y + h + 8] = 0
    assert np.abs(a - b).mean() < 0.5 < np.abs(b - c).mean()
    assert cam.truth(1)["angles_deg"] == poses[0].as_degrees() != cam.truth(2)["angles_deg"]
