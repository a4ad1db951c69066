"""A camera on another machine stamps its exposures on its own clock (hal.jpeg_stamp's ``softhand-camera-ns``):
an MJPEG server on a socket, read through OpenCV as any camera URL, whose clock runs 12 days ahead of this
machine's. The reader maps every stamp to this machine's clock by the frames' least delay (hal.clock_map):
each frame's exposure comes out on our clock, never after its arrival, late by the link's least delay."""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import ClassVar

import cv2
import numpy as np
import pytest

from hal.camera import open_source
from hal.jpeg_stamp import CAMERA_PREFIX, stamp_jpeg

AHEAD_NS = 12 * 24 * 3600 * 10**9  # the camera's clock: twelve days ahead of ours
FPS = 30.0


class _Camera(BaseHTTPRequestHandler):
    """Serves /stream.mjpg: a frame every 1/FPS s, each stamped on the camera's clock when it is "exposed"
    (the moment before it is sent), the true exposures on our clock kept in ``exposed``."""

    exposed: ClassVar[list[int]] = []
    image = cv2.imencode(".jpg", np.full((48, 64, 3), 120, np.uint8))[1].tobytes()

    def log_message(self, format, *args) -> None:
        pass

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        self.end_headers()
        try:
            while True:
                now = time.monotonic_ns()
                _Camera.exposed.append(now)
                jpeg = stamp_jpeg(self.image, now + AHEAD_NS, CAMERA_PREFIX)
                head = f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
                self.wfile.write(head.encode() + jpeg + b"\r\n")
                self.wfile.flush()
                time.sleep(1.0 / FPS)  # the camera's frame period (the server's, not the test's pace)
        except (BrokenPipeError, ConnectionResetError):
            return


@pytest.mark.timeout(60)
def test_exposures_on_a_camera_s_own_clock_come_out_on_ours():
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Camera)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    source = open_source(f"http://127.0.0.1:{server.server_port}/stream.mjpg", timeout_s=5.0)
    try:
        frames = [source.read() for _ in range(40)]
    finally:
        source.close()
        server.shutdown()
        server.server_close()
    true = set(_Camera.exposed)
    for f in frames[10:]:  # a few frames for the least delay to be found
        assert f.exposure_ns and f.exposure_ns <= f.time_ns
        # the true exposure of this frame: the latest one the camera took up to the mapped time
        exposed = max(t for t in true if t <= f.exposure_ns)
        assert 0 <= f.exposure_ns - exposed < 20_000_000  # late by the least delay only (loopback)
        assert f.time_ns - f.exposure_ns < 1_000_000_000
    assert source.clock.restarts == 0
