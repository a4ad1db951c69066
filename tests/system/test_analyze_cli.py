"""``softhand analyze`` as a user runs it: a subprocess on a run folder, outputs checked, bad input one line."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from sim.synthetic_run import write_synthetic_run

ROOT = Path(__file__).resolve().parents[2]
HUMAN = ROOT / "examples" / "analysis" / "human_grasp.csv"
CONFIG = ROOT / "examples" / "analysis" / "default.toml"


def softhand(*args: str, timeout: float = 90) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "softhand", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


@pytest.mark.timeout(120)
def test_analyze_a_run_with_human_data(tmp_path):
    run = write_synthetic_run(tmp_path / "run", seed=7)
    out = tmp_path / "report"
    proc = softhand("analyze", run, "--human", HUMAN, "--config", CONFIG, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert f"report: {out / 'report.html'}" in proc.stdout
    for name in (
        "report.md",
        "report.html",
        "metrics.json",
        "angles.png",
        "pressure_angle.png",
        "contributions.png",
        "correlation.png",
        "efficacy.png",
    ):
        assert (out / name).stat().st_size > 1000, name
    metrics = json.loads(
        (out / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(f"metrics has {c}")
    )
    assert metrics["human"]["source"] == "human_grasp.csv"
    assert metrics["correlation"]["aligned_stages"] == ["grasp", "hold", "bidirectional", "release"]
    assert metrics["correlation"]["pearson_r"]["F2"]["middle"] > 0.8
    summary = json.loads((run / "summary.json").read_text())
    # with --out the whole analysis goes there: the run folder is left as it was
    assert not (run / "analysis.rrd").exists()
    entry = RrdReader(out / "analysis.rrd").recordings()[0]
    assert entry.recording_id == summary["recording_id"]
    rerun_cli = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if rerun_cli:
        verify = subprocess.run(
            [rerun_cli, "rrd", "verify", str(out / "analysis.rrd")],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert verify.returncode == 0, verify.stderr


@pytest.mark.timeout(60)
def test_bad_inputs_are_one_line_errors(tmp_path):
    proc = softhand("analyze", tmp_path / "missing")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"softhand: error: run folder {tmp_path / 'missing'} does not exist or is not a folder"
    ]
    run = write_synthetic_run(tmp_path / "run", seed=8, duration_s=4.0, rrd=False)
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((5, 21, 2)))
    proc = softhand("analyze", run, "--human", bad, "--no-rerun")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "(frames, 21, 3)" in lines[0] and "Traceback" not in proc.stderr
    assert not (run / "analysis").exists() or not (run / "analysis" / "report.md").exists()


@pytest.mark.timeout(90)
def test_generated_human_follows_the_run(tmp_path):
    run = write_synthetic_run(tmp_path / "run", seed=9, duration_s=9.0, rrd=False)
    proc = softhand("analyze", run, "--generate-human", "--no-rerun", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    assert (run / "human_generated.csv").exists()
    # no figure drawn, the rest written as always
    report = run / "analysis"
    assert not list(report.glob("*.png")) and "<img" not in (report / "report.html").read_text()
    assert (report / "series.csv").exists() and (report / "correlation.csv").exists()
    metrics = json.loads((run / "analysis" / "metrics.json").read_text())
    assert metrics["human"]["source"] == "human_generated.csv"
    assert metrics["correlation"]["aligned_stages"] == ["grasp", "hold", "bidirectional", "release"]
    assert not (run / "analysis.rrd").exists()
    both = softhand("analyze", run, "--generate-human", "--human", HUMAN)
    assert both.returncode == 2 and "not both" in both.stderr
