"""From rendered mirror-rig frames to the report: ``softhand reconstruct`` writes frames.csv and trial.rrd,
the plant's pressures join them (as the controller's Recorder will), and ``softhand analyze`` reads the
result. This pins the frames.csv contract between the vision and analysis packages with real files."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from rerun.chunk import RrdReader

from kinematics.model import HandConfig
from kinematics.names import FINGERS, PALM
from sim.synthetic_run import write_synthetic_run

ROOT = Path(__file__).resolve().parents[2]
CALIB = ROOT / "examples" / "calib" / "sim.toml"


def softhand(*args: object, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "softhand", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.timeout(180)
def test_reconstructed_run_is_analysed(tmp_path):
    from sim.render import Renderer
    from vision.calib import load_calib

    truth = write_synthetic_run(tmp_path / "truth", seed=5, fps=2.0, failures=False, rrd=False)
    rows = _rows(truth / "frames.csv")
    renderer = Renderer(load_calib(CALIB), seed=1)
    images = tmp_path / "images"
    images.mkdir()
    for i, row in enumerate(rows):
        config = HandConfig.from_degrees(
            palm=[float(row[f"{p}_phi_deg"]) for p in PALM],
            phi=[float(row[f"{f}_phi_deg"]) for f in FINGERS],
            theta=[float(row[f"{f}_theta_deg"]) for f in FINGERS],
        )
        cv2.imwrite(
            str(images / f"{i:04d}.png"),
            renderer.render(config, frame_index=i).image,
            [cv2.IMWRITE_PNG_COMPRESSION, 1],
        )
    run = tmp_path / "run"
    proc = softhand(
        "reconstruct", images, "--calib", CALIB, "--out", run, "--fps", 2, "--quiet", "--image-every", 0
    )
    assert proc.returncode == 0, proc.stderr
    recon = _rows(run / "frames.csv")
    assert len(recon) == len(rows)
    for a, b in zip(recon, rows, strict=True):
        for key in a:
            if key.endswith(("_pressure_kpa", "_setpoint_kpa")):
                a[key] = b[key]
    with (run / "frames.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(recon[0]))
        writer.writeheader()
        writer.writerows(recon)
    shutil.copy(truth / "events.csv", run / "events.csv")

    proc = softhand("analyze", run, "--generate-human", "--no-plots")  # the tables' contract, not the figures
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((run / "analysis" / "metrics.json").read_text())
    assert metrics["run"]["frames"] == len(rows)
    assert metrics["run"]["reconstruction_rate"] > 0.8
    assert metrics["pressure_angle"]["F1"]["loading"]["r2"] > 0.9
    assert metrics["correlation"]["pearson_r"]["F1"]["index"] > 0.7
    trial = RrdReader(run / "trial.rrd").recordings()[0]
    analysis = RrdReader(run / "analysis.rrd").recordings()[0]
    assert (analysis.application_id, analysis.recording_id) == (trial.application_id, trial.recording_id)
    assert metrics["run"]["recording_id"] == trial.recording_id
