"""The simulated camera renders only while someone looks, and a request after an idle spell gets a fresh frame."""

from __future__ import annotations

import json
import time
import urllib.request
from collections.abc import Iterator

import pytest

from kinematics.model import HandConfig
from sim.app import wait_until
from sim.camera import BOUNDARY, SimCamera

IDLE_S = 0.3


@pytest.fixture
def camera() -> Iterator[tuple[SimCamera, list[int]]]:
    poses: list[int] = []

    def pose() -> tuple[int, HandConfig]:
        poses.append(time.monotonic_ns())
        return poses[-1], HandConfig.from_degrees(theta=(30,) * 6)

    cam = SimCamera(pose, fps=30.0, port=0, seed=2, idle_s=IDLE_S)
    cam.start()
    try:
        yield cam, poses
    finally:
        cam.stop()


def _get(cam: SimCamera, path: str) -> bytes:
    with urllib.request.urlopen(cam.url.replace("/stream.mjpg", path), timeout=5) as r:
        return r.read()


@pytest.mark.timeout(30)
def test_an_idle_camera_renders_nothing_until_asked(camera) -> None:
    cam, poses = camera
    # nobody has asked since start: one frame (rendered by start), then none
    assert not wait_until(lambda: cam.frame_index > 0, 3 * IDLE_S, poll_s=0.02)
    assert len(poses) == 1
    asked = time.monotonic_ns()
    truth = json.loads(_get(cam, "/truth/latest"))
    # the request woke it: a fresh frame, captured after the request, not the one from start
    assert truth["frame"] >= 1 and truth["time_ns"] >= asked
    assert _get(cam, "/frame.jpg")[:2] == b"\xff\xd8"
    # it keeps rendering for a while after, then stops again (a frame in flight at most)
    assert wait_until(lambda: cam.frame_index >= 3, 5.0, poll_s=0.02)
    assert wait_until(lambda: not cam.wanted, 5.0, poll_s=0.02)
    settled = cam.frame_index
    assert not wait_until(lambda: cam.frame_index > settled + 1, 3 * IDLE_S, poll_s=0.02)


@pytest.mark.timeout(30)
def test_a_stream_client_keeps_it_rendering_and_nothing_renders_unseen(camera) -> None:
    cam, poses = camera
    assert not wait_until(lambda: cam.frame_index > 0, 2 * IDLE_S, poll_s=0.02)
    with urllib.request.urlopen(cam.url, timeout=5) as r:
        frames = []
        started = time.monotonic()
        while time.monotonic() - started < 3 * IDLE_S:  # longer than idle_s: the open stream is the demand
            head = r.readline()
            if head.strip() != f"--{BOUNDARY}".encode():
                continue
            r.readline()  # Content-Type
            length = int(r.readline().split(b":")[1])
            r.readline()
            frames.append(r.read(length))
        assert all(f[:2] == b"\xff\xd8" for f in frames)
        assert len(frames) >= 5
        # as many renders as frames sent, plus the one from start: nothing rendered that nobody got
        assert len(poses) - 1 <= len(frames) + 3
