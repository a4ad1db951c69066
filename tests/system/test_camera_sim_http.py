"""The simulated camera in another process, read over HTTP with OpenCV: timestamps, latency, faults."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from hal.camera import CameraStalled, open_source
from kinematics.names import FINGERS
from vision.calib import sim_calib
from vision.framecode import read_frame_code

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def camera():
    with subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("_simcam_proc.py")), "10"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    ) as proc:
        try:
            url = proc.stdout.readline().strip()
            assert url.startswith("http://127.0.0.1:") and url.endswith("/stream.mjpg"), url
            yield proc, url
        finally:
            if proc.poll() is None:
                proc.stdin.write("quit\n")
                proc.stdin.flush()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def _command(proc, text: str) -> None:
    proc.stdin.write(text + "\n")
    proc.stdin.flush()
    assert proc.stdout.readline().strip() == text


@pytest.mark.timeout(60)
def test_frames_over_http_are_timestamped_and_their_latency_measured(camera):
    _proc, url = camera
    calib = sim_calib()
    with open_source(url, timeout_s=3.0) as src:
        frames = [src.read() for _ in range(12)]
        stamps = [f.time_ns for f in frames]
        assert all(b > a for a, b in itertools.pairwise(stamps))
        assert all(f.image is not None and f.image.shape == (960, 1280, 3) for f in frames)
        latencies = []
        indexes = []
        for f in frames[2:]:  # the first parts may wait in FFmpeg's probing buffer
            index = read_frame_code(f.image, calib.frame_code)
            assert index is not None
            indexes.append(index)
            with urllib.request.urlopen(url.replace("stream.mjpg", f"truth/{index}"), timeout=5) as resp:
                truth = json.loads(resp.read())
            assert truth["frame"] == index
            assert set(truth["tips_mm"]) == set(FINGERS)
            assert "F1_theta_deg" in truth["angles_deg"]
            latencies.append((f.time_ns - truth["time_ns"]) / 1e6)
        assert indexes == sorted(indexes) and len(set(indexes)) == len(indexes)
        lat = np.array(latencies)
        # one clock in both processes: arrival after capture, and well within a second on this machine
        assert (lat > 0).all()
        assert np.median(lat) < 500.0


@pytest.mark.timeout(60)
def test_a_frozen_camera_is_reported_and_recovers(camera):
    proc, url = camera
    with open_source(url, timeout_s=3.0) as src:
        src.read()
        _command(proc, "fault frozen")
        deadline = time.monotonic() + 10.0
        with pytest.raises(CameraStalled, match=r"no frame for 1\.0 s"):
            while time.monotonic() < deadline:
                src.read(timeout_s=1.0)
        _command(proc, "fault none")
        assert src.read(timeout_s=5.0).image is not None


@pytest.mark.timeout(60)
def test_corrupt_frames_fail_reconstruction_with_a_reason(camera):
    from kinematics.model import HandModel
    from kinematics.workspace import WorkspaceDatabase
    from vision.reconstruct import Reconstructor

    proc, url = camera
    model = HandModel()
    recon = Reconstructor(sim_calib(), model, WorkspaceDatabase.build(model))
    with open_source(url, timeout_s=3.0) as src:
        assert recon.reconstruct(src.read().image).frame is None  # a good frame goes through
        _command(proc, "fault corrupt")
        failures = []
        deadline = time.monotonic() + 15.0
        while len(failures) < 3 and time.monotonic() < deadline:
            frame = src.read(timeout_s=3.0)
            out = recon.reconstruct(frame.image)
            if not out.ok:
                failures.append(out.failure)
        assert len(failures) == 3, failures
        assert all(failures)
        _command(proc, "fault none")


@pytest.mark.timeout(60)
def test_a_camera_that_goes_away_is_reported_not_hung_on(camera):
    proc, url = camera
    with open_source(url, timeout_s=2.0) as src:
        assert src.read().image is not None
        proc.kill()
        proc.wait(timeout=10)
        started = time.monotonic()
        with pytest.raises(CameraStalled, match=r"no frame for 2\.0 s"):
            while time.monotonic() - started < 20.0:
                src.read()
        assert time.monotonic() - started < 20.0
