"""``softhand demo --json`` as `make demo` runs it (a shorter trial): the simulated rig started and stopped
by the command itself, online reconstruction, the analysis report, and the figures it promises."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.system.runhelp import SHORT_BIDIRECTIONAL, softhand


@pytest.mark.timeout(180)
def test_demo_runs_the_sim_reconstructs_analyses_and_prints_its_figures(tmp_path):
    trial = tmp_path / "trial.toml"
    trial.write_text(SHORT_BIDIRECTIONAL, encoding="utf-8")
    proc = softhand("demo", "--trial", str(trial), "--out", str(tmp_path / "runs"), "--json")
    out, err = proc.communicate(timeout=170)
    assert proc.returncode == 0, (out[-2000:], err[-2000:])
    figures = json.loads(out)
    assert set(figures) >= {
        "run_dir",
        "duration_s",
        "samples",
        "frames",
        "reconstruction_rate",
        "bending_error_deg",
        "faults",
    }
    assert figures["faults"] == [] and figures["final_state"] == "done"
    assert figures["duration_s"] == pytest.approx(5.0, abs=0.5)
    assert (
        figures["samples"] > 0.5 * 100 * figures["duration_s"]
    )  # the 100 Hz loop (a loaded machine skips cycles)
    assert figures["frames"] > 0 and 0.0 < figures["reconstruction_rate"] <= 1.0
    assert figures["bending_error_deg"]["median"] <= 1.0  # the vision target, online, on clean frames
    run_dir = Path(figures["run_dir"])
    assert run_dir.is_relative_to(tmp_path / "runs")
    for name in ("trial.rrd", "samples.csv", "frames.csv", "events.csv", "summary.json"):
        assert (run_dir / name).stat().st_size > 0, name
    report = Path(figures["analysis"]["report_html"])
    assert report.exists() and report.stat().st_size > 10_000  # the plots are embedded
    metrics = json.loads((report.parent / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["human"]["source"].startswith("generated") and metrics["human"]["frames"] > 0
    assert metrics["correlation"]["pearson_r"], (
        "the soft fingers are correlated with the generated human grasp"
    )
