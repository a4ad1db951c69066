"""``softhand calibrate`` end to end on the simulated rig, against its true optics (issue 16's figures).

60 ChArUco board frames and one frame of the hand at rest are rendered through the true pinhole
calibration (``examples/calib/sim_pinhole.toml``; the board by :func:`sim.board_render.render_board`, the
hand by the simulated camera with its default realism) and written as PNG files; ``softhand calibrate``
runs on them in its own process with the orthographic calibration's regions alone (``--views-from
examples/calib/sim.toml``) and ``--hand-rest``. Printed: the reprojection RMS per view (target ≤ 0.3 px),
each view's camera centre and rotation against the truth (≤ 1 mm, ≤ 0.2°), and the same random frames
reconstructed with the calibration written and with the true one (``evaluate(..., also=...)``): the median
and p95 bending error of each (the calibrated one's median within 0.05° of the true one's).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from evaluation.board_synth import board_poses
from evaluation.vision_eval import evaluate
from kinematics.model import HandConfig, HandModel
from sim.board_render import render_board
from sim.render import Renderer
from vision.calib import load_calib, ortho_calib_path, pinhole_calib_path
from vision.charuco import default_board

BOARD_FRAMES = 60
EVAL_FRAMES = 100


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a @ b.T) - 1) / 2, -1.0, 1.0))))


def _calibrate(folder: Path) -> tuple[Path, dict]:
    truth = load_calib(pinhole_calib_path())
    board = default_board()
    frames = folder / "frames"
    frames.mkdir()
    for k, (rvec, tvec) in enumerate(board_poses(truth, board, BOARD_FRAMES, seed=0)):
        cv2.imwrite(str(frames / f"board_{k:03d}.png"), render_board(truth, board, rvec, tvec))
    rest = folder / "rest.png"
    cv2.imwrite(str(rest), Renderer(truth, HandModel(), seed=0).render(HandConfig.zeros()).image)
    out = folder / "calib.toml"
    cmd = [
        sys.executable,
        "-m",
        "softhand",
        "calibrate",
        str(frames),
        "--views-from",
        str(ortho_calib_path()),
    ]
    proc = subprocess.run(
        [*cmd, "--hand-rest", str(rest), "--out", str(out)], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise RuntimeError(f"softhand calibrate failed ({proc.returncode}): {proc.stderr}")
    return out, json.loads(out.with_suffix(".report.json").read_text())


def run() -> list[str]:
    truth = load_calib(pinhole_calib_path())
    with tempfile.TemporaryDirectory() as tmp:
        out, report = _calibrate(Path(tmp))
        fitted = load_calib(out)
        lines = [f"softhand calibrate from {BOARD_FRAMES} rendered board frames and a rest frame:"]
        for name, view in truth.views.items():
            got = fitted.views[name]
            lines.append(
                f"  {name}: reprojection RMS {report['views'][name]['rms_px']:.3f} px "
                f"({report['views'][name]['rms_px'] / 0.3:.2f}× 0.3 px), centre "
                f"{np.linalg.norm(got.center - view.center):.3f} mm off (/1 mm), rotation "
                f"{_angle_deg(got.rotation, view.rotation):.3f}° off (/0.2°)"
            )
        lines.append(f"  registration RMS {report['registration']['rms_mm']:.3f} mm")
        result = evaluate(EVAL_FRAMES, seed=3, calib_path=pinhole_calib_path(), also={"calibrated": out})
    cal = result["also"]["calibrated"]
    t, c = result["bending_error_deg"], cal["bending_error_deg"]
    lines.append(
        f"  {EVAL_FRAMES} frames reconstructed with the true / the calibrated optics: rate "
        f"{result['reconstruction_rate']:.3f} / {cal['reconstruction_rate']:.3f}, θ median {t['median']:.3f}° / "
        f"{c['median']:.3f}° (difference {c['median'] - t['median']:+.3f}°, target within ±0.05°), p95 "
        f"{t['p95']:.2f}° / {c['p95']:.2f}°"
    )
    return lines
