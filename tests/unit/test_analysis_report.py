"""The whole analysis on a synthetic run: report files, metrics without NaN, analysis.rrd read back by rerun."""

from __future__ import annotations

import base64
import csv
import json
import re

import numpy as np
import pytest
from rerun.chunk import RrdReader

from analysis.human import generate_human_grasp
from analysis.metrics import frame_outcomes
from analysis.pipeline import analyze_run
from sim.synthetic_run import write_synthetic_run

PNG = b"\x89PNG\r\n\x1a\n"
# the module's fixture runs the whole analysis (about 20 s of CPU, the law fits and their figure included):
# on a machine shared by several sessions its wall time can pass the 60 s default
pytestmark = pytest.mark.timeout(150)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    run = write_synthetic_run(tmp_path_factory.mktemp("run") / "run", seed=4)
    return analyze_run(run, human=generate_human_grasp(seed=4))


def _no_nan(text):
    def bad(token):
        raise AssertionError(f"metrics.json holds {token}")

    return json.loads(text, parse_constant=bad)


def test_report_files(result):
    out = result.out_dir
    for name in ("angles", "pressure_angle", "actuator_laws", "contributions", "correlation", "efficacy"):
        data = (out / f"{name}.png").read_bytes()
        assert data.startswith(PNG) and len(data) > 20_000, name
    md = (out / "report.md").read_text()
    for name in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (out / name).exists()
    assert "F6, the vice thumb, has no human counterpart" in md
    assert re.search(r"\bnan\b", md.lower()) is None


def test_html_is_self_contained(result):
    html = result.report_html.read_text()
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert len(images) == 6
    assert all(base64.b64decode(i).startswith(PNG) for i in images)
    assert 'src="http' not in html and '.png"' not in html
    assert re.search(r">\s*nan\s*<", html.lower()) is None


def test_the_identified_laws_are_reported_per_channel(result):
    m = _no_nan((result.out_dir / "metrics.json").read_text())["actuator_laws"]
    f1 = m["F1"]
    assert f1["frames"] > 100 and 0 <= f1["residual_rms_deg"] < 0.2 * (
        f1["range_deg"][1] - f1["range_deg"][0]
    )
    assert f1["hysteresis_deg"] > 0 and f1["lag_s"] >= 0
    md = result.report_md.read_text()
    assert "## Identified pressure → angle laws" in md and "![Identified laws" in md
    for c, law in m.items():
        assert ("note" in law) != ("residual_rms_deg" in law), c


def test_metrics(result):
    m = _no_nan((result.out_dir / "metrics.json").read_text())
    assert m["run"]["frames"] == 220
    assert m["run"]["faults"] == []
    assert [s["name"] for s in m["stages"]] == ["rest", "grasp", "hold", "bidirectional", "release"]
    assert [s["s"] for s in m["stages"]] == [0, 0, 0, 1, 1]
    f1 = m["pressure_angle"]["F1"]
    assert f1["loading"]["r2"] > 0.95 and f1["unloading"]["r2"] > 0.95
    # The plant's play operator alone opens the loop by 2 × 6 kPa × 1.5 °/kPa = 18°; the bending lag adds to it.
    assert 15.0 < f1["hysteresis_mean_deg"] < 40.0
    # Pressure lag 0.25 s plus bending lag 0.1 s, and the play operator's dead band on reversal.
    assert 0.25 <= f1["lag_s"] <= 1.0
    shares = m["contributions"]["robot_all_fingers"]["trial"]
    assert sum(shares.values()) == pytest.approx(1.0)
    assert m["contributions"]["human"]["trial"]["index"] > 0
    r = m["correlation"]["pearson_r"]
    assert r["F1"]["index"] > 0.8 and r["F5"]["thumb"] > 0.8
    eff = m["efficacy"]
    assert eff["robot"]["Q"]["max"] > 0.5
    assert eff["robot"]["frames_without_Q"] > 0  # the synthetic occlusion
    assert set(eff["indexes_without_human_counterpart"]) == {"F6_bending", "F6_F3_distance", "F6_F4_distance"}
    assert eff["human"]["Q_B"]["max"] == pytest.approx(0.0)  # a human is in single-direction status
    assert set(eff["robot_by_kind"]) == {"bending", "distance"} == set(eff["human_by_kind"])
    assert eff["robot_by_kind"]["distance"]["weights"].keys() == {
        "F5_F1_distance",
        "F5_F2_distance",
        "F6_F3_distance",
        "F6_F4_distance",
    }


def test_efficacy_follows_the_stages(result):
    eff, labels = result.efficacy, result.labels
    q_b = eff.Q_B
    assert np.nanmax(np.abs(q_b[labels == "grasp"])) == pytest.approx(0.0)
    assert np.nanmax(q_b[labels == "bidirectional"]) > 0.1
    q_s = eff.Q_S
    assert np.nanmean(q_s[labels == "hold"]) > np.nanmean(q_s[labels == "rest"]) + 0.3


def _series(reader, entity):
    t, v, f = [], [], []
    for chunk in reader.stream():
        if chunk.entity_path == entity:
            rb = chunk.to_record_batch()
            t += [x.value / 1e9 for x in rb.column("time")]
            v += [x[0] for x in rb.column("Scalars:scalars").to_pylist()]
            if "frame" in rb.schema.names:
                f += rb.column("frame").to_pylist()
    return np.array(t), np.array(v), np.array(f)


def test_analysis_rrd_merges_with_the_trial_recording(result):
    run = result.run
    trial = RrdReader(run.path / "trial.rrd").recordings()[0]
    reader = RrdReader(run.path / "analysis.rrd")
    entry = reader.recordings()[0]
    assert entry.recording_id == run.summary["recording_id"] == trial.recording_id
    assert entry.application_id == trial.application_id
    entities = {c.entity_path for c in reader.stream()}
    assert {
        "/analysis/efficacy/Q",
        "/analysis/smoothed/F1/theta_deg",
        "/analysis/human/index/bending_deg",
    } <= entities
    assert "/analysis/correlation/sliding/F1" in entities and "/analysis/report" in entities
    t, v, f = _series(reader, "/analysis/efficacy/Q")
    ok = np.isfinite(result.efficacy.Q)
    assert v.size == ok.sum()
    order = np.argsort(f)
    np.testing.assert_allclose(v[order], result.efficacy.Q[ok])
    np.testing.assert_allclose(t[order], run.time_s[ok], atol=1e-9)
    np.testing.assert_array_equal(f[order], run.frame[ok])


def test_without_human(tmp_path):
    run = write_synthetic_run(tmp_path / "run", seed=1, duration_s=6.0, rrd=False)
    res = analyze_run(run, out_dir=tmp_path / "out")
    assert not (tmp_path / "out" / "correlation.png").exists()
    assert "No human-hand sequence was given" in res.report_md.read_text()
    m = _no_nan((tmp_path / "out" / "metrics.json").read_text())
    assert "correlation" not in m and "human" not in m["efficacy"]
    entry = RrdReader(tmp_path / "out" / "analysis.rrd").recordings()[0]  # beside the report it belongs to
    assert entry.recording_id == m["run"]["recording_id"]
    assert not (run / "analysis.rrd").exists(), "an analysis written elsewhere leaves the run folder as it is"


def test_finger_never_reconstructed(tmp_path):
    run = write_synthetic_run(tmp_path / "run", seed=2, duration_s=6.0, rrd=False)
    with (run / "frames.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for key in ("theta_deg", "phi_deg", "tip_x_mm", "tip_y_mm", "tip_z_mm"):
            r[f"F6_{key}"] = ""
        r["F6_ok"] = "0"
    with (run / "frames.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with (run / "events.csv").open("a", newline="") as fh:
        csv.writer(fh).writerow(["5.5", "fault", "runner", "control loop stalled for 292 ms; vented"])
    # the metrics and the report's words for a finger never seen, not the figures (drawn by the fixture)
    res = analyze_run(run, human=generate_human_grasp(seed=2), rerun=False, plots=False)
    m = _no_nan(res.files["metrics"].read_text())
    assert m["efficacy"]["indexes_without_value"] == ["F6_bending", "F6_F3_distance", "F6_F4_distance"]
    assert m["efficacy"]["robot"]["Q"]["frames_with_value"] > 100
    assert sum(m["efficacy"]["robot"]["weights"].values()) == pytest.approx(1.0)
    assert m["pressure_angle"]["F6"]["loading"] is None and m["pressure_angle"]["F6"]["notes"]
    assert m["correlation"]["pearson_r"]["F6"]["thumb"] is None
    assert "no value in any frame" in res.report_md.read_text()
    assert m["run"]["faults"] == [
        {"time_s": 5.5, "source": "runner", "detail": "control loop stalled for 292 ms; vented"}
    ]
    assert "Faults during the run:** 5.50 s runner: control loop stalled" in res.report_md.read_text()
    assert not (run / "analysis.rrd").exists()


def test_series_tables(result):
    with (result.out_dir / "series.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == result.run.n_frames
    q = np.array([float(r["Q"]) if r["Q"] else np.nan for r in rows])
    np.testing.assert_allclose(q, result.efficacy.Q, rtol=1e-5, equal_nan=True)
    assert {r["stage"] for r in rows} == {"rest", "grasp", "hold", "bidirectional", "release"}
    assert {r["s"] for r in rows if r["stage"] == "bidirectional"} == {"1"}
    assert "F5_F1_distance_mm" in rows[0] and "F1_theta_smoothed_deg" in rows[0]
    with (result.out_dir / "correlation.csv").open(newline="") as fh:
        corr = list(csv.DictReader(fh))
    assert len(corr) == result.human.sliding_tau.size
    assert float(corr[0]["F1_index_r"]) == pytest.approx(result.human.sliding["F1"][0], rel=1e-5)


def test_dropped_failed_and_missing_frames_are_counted_apart(result):
    ok = np.array([True, False, False, False, False])
    why = ["", "dropped: reconstruction busy (frame queue full)", "F1: tip not found", "missing row", ""]
    assert frame_outcomes(ok, why) == {"dropped": 1, "failed": 2, "missing": 1}
    run = json.loads((result.out_dir / "metrics.json").read_text())["run"]
    parts = ("frames_reconstructed", "frames_dropped", "frames_failed", "frames_missing")
    assert sum(run[k] for k in parts) == run["frames"]
    md = (result.out_dir / "report.md").read_text()
    assert f"{run['frames_dropped']} dropped (the reconstruction was busy" in md
    assert f"{run['frames_failed']} failed (reconstructed with no pose)" in md


def test_a_laws_figure_of_channels_without_laws_keeps_its_layout(tmp_path):
    """Every channel with too few frames for a law: each panel says why in a note of a few lines, and the
    figure is still laid out (a note wrapped to the figure's width left tight_layout no room: a warning,
    an error here)."""
    from analysis.plots import plot_laws

    run = write_synthetic_run(tmp_path / "run", seed=3, duration_s=6.0, rrd=False)
    with (run / "frames.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for i, r in enumerate(rows):
        if i % 10:  # a camera that delivered one frame in ten
            for key in r:
                if key.endswith(("_theta_deg", "_phi_deg")):
                    r[key] = ""
    with (run / "frames.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    result = analyze_run(run, out_dir=tmp_path / "out", rerun=False, plots=False)
    notes = result.law_fits.notes
    assert len(notes) == 9 and len(result.law_fits.short) >= 6  # too few frames, the longest note
    assert plot_laws(result, tmp_path / "laws.png").read_bytes().startswith(PNG)
