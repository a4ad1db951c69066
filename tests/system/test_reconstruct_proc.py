"""The reconstruction's own process, fed a camera's JPEG bytes: it decodes them and reads the frame code
there, and gives the record the same frame's pixels give."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from controller.reconstruct_proc import ProcessReconstructor
from hal.camera import CORRUPT, decode_jpeg
from kinematics.model import HandModel
from sim.render import Renderer
from vision.calib import default_calib_path, load_calib


@pytest.mark.timeout(180)
def test_jpeg_bytes_are_reconstructed_in_the_child_as_their_pixels_are():
    calib = load_calib(default_calib_path())
    model = HandModel()
    config = model.random_config(np.random.default_rng(4))
    image = Renderer(calib, model, seed=2).render(config, frame_index=37).image
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    jpeg = buf.tobytes()
    with ProcessReconstructor(default_calib_path()) as recon:
        from_jpeg = recon.reconstruct_jpeg(jpeg, 5)
        from_pixels = recon.reconstruct(decode_jpeg(jpeg), 5)
        broken = recon.reconstruct_jpeg(jpeg[:2] + bytes(1000), 6)
    assert from_jpeg.ok and from_jpeg.frame == 5
    np.testing.assert_array_equal(from_jpeg.theta_deg, from_pixels.theta_deg)
    np.testing.assert_array_equal(from_jpeg.palm_deg, from_pixels.palm_deg)
    assert from_jpeg.code == 37  # read in the child from the decoded pixels
    assert from_jpeg.timings_ms["decode_ms"] > 0 and "decode_ms" not in from_pixels.timings_ms
    assert not broken.ok and broken.failure == CORRUPT and broken.frame == 6
