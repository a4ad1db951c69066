"""``softhand calibrate`` in its own process on rendered ChArUco board frames (PNG files in a folder): the
simulated rig's true optics (examples/calib/sim_pinhole.toml) recovered from the orthographic calibration's
regions alone, within issue 16's figures; and ``softhand calibrate board`` writes a board OpenCV reads."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from evaluation.board_synth import board_poses
from sim.board_render import render_board
from vision.calib import load_calib
from vision.charuco import default_board

ROOT = Path(__file__).resolve().parents[2]
TRUTH = ROOT / "examples" / "calib" / "sim_pinhole.toml"
ROUGH = (
    ROOT / "examples" / "calib" / "sim.toml"
)  # its regions and flips; its orthographic views say nothing else
FRAMES = 60  # issue 16: at most 60


def _softhand(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "softhand", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a @ b.T) - 1) / 2, -1.0, 1.0))))


@pytest.mark.timeout(900)  # rendering 60 frames of ray-cast board takes minutes on a loaded machine
def test_calibrate_recovers_the_simulated_rigs_optics(tmp_path):
    truth = load_calib(TRUTH)
    board = default_board()
    poses = board_poses(truth, board, FRAMES, seed=0)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, (rvec, tvec) in enumerate(poses):
        assert cv2.imwrite(str(folder / f"board_{k:03d}.png"), render_board(truth, board, rvec, tvec))
    out = tmp_path / "calib.toml"
    proc = _softhand("calibrate", folder, "--views-from", ROUGH, "--out", out)
    assert proc.returncode == 0, proc.stderr
    print(proc.stdout)  # the command's report, shown by pytest -rA
    assert "RMS px" in proc.stdout and "time" in proc.stdout, proc.stdout
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["frame"] == "board"
    fitted = load_calib(out)  # the written calib.toml is valid
    # not registered: its world is the gauge frame's board; the known pose of that board takes it to the hand
    gauge = sorted(folder.iterdir()).index(Path(report["gauge_frame"]))
    rb = cv2.Rodrigues(np.asarray(poses[gauge][0], float).reshape(3, 1))[0]
    tb = np.asarray(poses[gauge][1], float)
    assert set(fitted.views) == set(truth.views)
    for name, true_view in truth.views.items():
        view = fitted.views[name]
        assert report["views"][name]["rms_px"] <= 0.3, (name, report["views"][name])
        rotation = view.rotation @ rb.T  # hand → camera
        centre = rb @ view.center + tb  # the camera centre in the hand frame
        assert np.linalg.norm(centre - true_view.center) <= 1.0, (name, centre, true_view.center)
        assert _angle_deg(rotation, true_view.rotation) <= 0.2, name
        assert 0.0 < report["views"][name]["coverage"] <= 1.0
    assert abs(fitted.camera.fx - truth.camera.fx) / truth.camera.fx < 0.005


def test_calibrate_board_writes_a_board_opencv_finds(tmp_path):
    out = tmp_path / "board.png"
    proc = _softhand("calibrate", "board", "--out", out)
    assert proc.returncode == 0, proc.stderr
    desc = json.loads(out.with_suffix(".json").read_text())
    image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    board = cv2.aruco.CharucoBoard(
        tuple(desc["squares"]),
        desc["square_mm"],
        desc["marker_mm"],
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, desc["dictionary"])),
    )
    _, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(image)
    assert ids is not None and len(ids) == len(board.getChessboardCorners())
    h, w = image.shape
    assert np.allclose([w, h], np.array(desc["printed_size_mm"]) * desc["px_per_mm"], atol=2)


def test_calibrate_refuses_frames_of_another_size_before_any_work(tmp_path):
    bad = tmp_path / "small.png"
    cv2.imwrite(str(bad), np.zeros((100, 200, 3), np.uint8))
    proc = _softhand("calibrate", bad, "--views-from", ROUGH)
    assert proc.returncode == 2
    assert "small.png" in proc.stderr and "200×100" in proc.stderr
