"""End to end: ``softhand run`` in its own process against ``softhand sim`` in another, a whole short
bidirectional trial at 30 fps with online reconstruction; the recording read back with rerun's reader."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from analysis.runfolder import read_run, read_samples
from kinematics.names import CHANNELS, FINGERS, PALM
from tests.system.runhelp import SHORT_BIDIRECTIONAL, rig_file, rrd_contents, softhand
from tests.system.simrig import SimRig


@pytest.fixture(scope="module")
def e2e(tmp_path_factory):
    folder = tmp_path_factory.mktemp("e2e")
    with SimRig(camera=True, fps=30.0) as sim:
        rig = rig_file(sim, folder)
        trial = folder / "trial.toml"
        trial.write_text(SHORT_BIDIRECTIONAL, encoding="utf-8")
        proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(folder / "runs"), "--json")
        out, err = proc.communicate(timeout=150)
        assert proc.returncode == 0, err[-3000:]
        summary = json.loads(out)
        device = sim.control.device()
    return Path(summary["run_dir"]), summary, device


@pytest.mark.timeout(200)
def test_trial_completes_and_ends_vented(e2e):
    run_dir, summary, device = e2e
    assert summary["final_state"] == "done" and summary["faults"] == []
    assert summary["duration_s"] == pytest.approx(5.0, abs=0.5)
    assert device["vent_coil"] is True  # the run ended vented
    cam = summary["camera"]
    # the camera ran through the whole trial: frames from its start to its end, no stall of a second.
    # How many per second a machine delivers is a speed figure: benchmarks/bench_controller.py prints it.
    with (run_dir / "frames.csv").open(newline="") as fh:
        times = [float(r["time_s"]) for r in csv.DictReader(fh)]
    assert times and times[0] < 1.0 and times[-1] > summary["duration_s"] - 1.0, (times[:1], times[-1:])
    assert max(b - a for a, b in itertools.pairwise(times)) < 1.0, "the camera stalled during the trial"
    assert cam["frames"] == summary["counts"]["frames"]
    assert summary["counts"]["reconstructed"] > 0
    assert cam["dropped_frames"] + summary["counts"]["reconstructed"] <= cam["frames"]


@pytest.mark.timeout(200)
def test_recording_reads_back_with_rerun(e2e):
    run_dir, summary, _ = e2e
    rows, timelines, frame_rows = rrd_contents(run_dir / "trial.rrd")
    assert {"time", "cycle", "frame"} <= timelines
    for c in CHANNELS:
        assert rows[f"/rig/pressure_kpa/{c}"] == summary["counts"]["samples"]
        assert rows[f"/rig/setpoint_kpa/{c}"] == summary["counts"]["samples"]
    assert frame_rows["/vision/ok"] == summary["counts"]["frames"]
    assert rows["/camera/image"] > 0 and rows["/hand/pose/tips"] > 0 and rows["/hand/pose/fingers"] > 0
    assert rows["/hand/frame"] == 1 and rows["/runner/state"] >= 2 and rows["/runner/steps"] > 0
    assert rows["/hand/F1/theta_deg"] > 0
    for view in ("top", "front", "back", "left", "right"):
        assert rows[f"/camera/views/{view}/region"] == 1 and rows[f"/camera/views/{view}/tips"] > 0
    reader = RrdReader(run_dir / "trial.rrd")
    assert reader.recordings()[0].recording_id == summary["recording_id"]
    assert len(reader.blueprints()) == 1  # the default layout travels with the recording


@pytest.mark.timeout(200)
def test_tables_are_complete(e2e):
    run_dir, summary, _ = e2e
    samples = read_samples(run_dir / "samples.csv")
    assert len(samples["cycle"]) == summary["counts"]["samples"]
    np.testing.assert_array_equal(samples["cycle"], np.arange(len(samples["cycle"])))
    assert samples["F3_setpoint_kpa"].min() == pytest.approx(-45.0)
    assert samples["F1_pressure_kpa"].max() > 100.0  # the plant followed over the wire
    run = read_run(run_dir)
    assert run.n_frames >= summary["counts"]["frames"]
    assert [m.name for m in run.marks] == ["rest", "grasp", "hold", "bidirectional", "release"]
    ok = run.ok.astype(bool)
    assert np.isfinite(run.theta_deg["F1"][ok]).all()
    # the simulated camera stamps each frame's exposure (the pose's time) into its JPEG: before the
    # frame's arrival, by the rendering, coding and transport, and in the frames' order
    stamped = np.isfinite(run.exposure_s)
    assert stamped[ok].all() and stamped.sum() >= 0.9 * summary["counts"]["frames"]
    late = run.time_s[stamped] - run.exposure_s[stamped]
    assert (late > 0).all() and (late < 1.0).all(), (late.min(), late.max())
    assert (np.diff(run.exposure_s[stamped]) > 0).all()
    # frames carry the pressures of the moment they arrived, interpolated between the cycles around it
    assert np.nanmax(run.pressure_kpa["F1"]) > 80.0
    for c in ("F1", "F3", "F6"):
        have = np.isfinite(
            run.setpoint_kpa[c]
        )  # rows read_run inserted for frames the camera skipped are NaN
        assert have.sum() >= 0.9 * summary["counts"]["frames"]
        expected = np.interp(run.time_s[have], samples["time_s"], samples[f"{c}_setpoint_kpa"])
        np.testing.assert_allclose(run.setpoint_kpa[c][have], expected, atol=0.05)
    assert set(summary) >= {
        "trial",
        "rig",
        "versions",
        "counts",
        "reconstruction_rate",
        "faults",
        "recording_id",
    }
    assert summary["ground_truth"]["frames_compared"] == summary["counts"]["reconstructed"]


@pytest.mark.timeout(200)
def test_online_reconstruction_median_bending_error_within_target(e2e):
    _, summary, _ = e2e
    gt = summary["ground_truth"]
    assert gt["frames_compared"] >= 10
    assert len(gt["bending_error_by_finger_deg"]) == len(FINGERS)
    # the vision target on clean frames (frames matched to the camera's truth by their frame-index code)
    assert gt["bending_error_deg"]["median"] <= 1.0, gt["bending_error_deg"]


@pytest.mark.timeout(200)
def test_online_reconstruction_p95_bending_error_and_rate_within_target(e2e):
    _, summary, _ = e2e
    assert summary["ground_truth"]["bending_error_deg"]["p95"] <= 3.0, summary["ground_truth"]
    # the vision target's rate (>= 99 % on clean frames), of the frames the reconstruction took; the
    # frames it could not keep up with are dropped and counted, not failures
    cam = summary["camera"]
    assert cam["attempted"] == cam["frames"] - cam["dropped_frames"] >= 10
    assert cam["success_rate"] >= 0.99, (cam, summary["ground_truth"].get("failures"))


@pytest.mark.timeout(260)
def test_the_run_reconstructed_again_has_the_online_angles_and_its_dropped_frames(e2e, tmp_path):
    """``softhand reconstruct RUN`` on the run folder's raw camera stream: every frame the online
    reconstruction did has the same angles to frames.csv's µ° (within 1e-6°), the frames it dropped
    while busy are reconstructed now, and ``softhand compare`` of the two reports both."""
    run_dir, _, _ = e2e
    proc = softhand("reconstruct", str(run_dir), "--out", str(tmp_path), "--workers", "0", "--quiet")
    _, err = proc.communicate(timeout=150)
    assert proc.returncode == 0, err[-3000:]
    with (run_dir / "frames.csv").open(newline="") as fh:
        online = {r["frame"]: r for r in csv.DictReader(fh)}
    with (tmp_path / "frames.csv").open(newline="") as fh:
        again = {r["frame"]: r for r in csv.DictReader(fh)}
    assert set(online) <= set(again), "frames of the online table missing from the re-reconstruction"
    angles = [f"{f}_{a}_deg" for f in FINGERS for a in ("theta", "phi")] + [f"{p}_phi_deg" for p in PALM]
    done = [k for k, r in online.items() if r["ok"] == "1"]
    assert done, "no frame was reconstructed online"
    for k in done:
        assert again[k]["ok"] == "1", f"frame {k}: ok online, {again[k]['failure']!r} again"
        diff = {c: (online[k][c], again[k][c]) for c in angles if online[k][c] != again[k][c]}
        assert not diff, f"frame {k}: angles differ (online, again): {diff}"
    # each frame's exposure, kept in camera/index.csv, comes back with it: the same as online's
    stamped = [k for k, r in online.items() if r["exposure_s"]]
    assert stamped, "the simulated camera stamps its frames"
    assert all(again[k]["exposure_s"] == online[k]["exposure_s"] for k in stamped)
    dropped = [k for k, r in online.items() if r["ok"] != "1"]
    redone = [k for k in dropped if again[k]["ok"] == "1"]
    # clean simulated frames: what the online reconstruction had no time for is reconstructed now
    assert len(redone) >= 0.9 * len(dropped), (len(redone), len(dropped))
    # and `softhand compare` says so: no angle moved, the dropped frames now reconstructed
    cmp = softhand("compare", str(run_dir), str(tmp_path), "--out", str(tmp_path / "cmp"), "--json")
    out, err = cmp.communicate(timeout=60)
    assert cmp.returncode == 0, err[-3000:]
    said = json.loads(out)
    assert said["frames_compared"] == len(online) and said["ok_to_failed"] == []
    assert sorted(said["failed_to_ok"]) == sorted(int(k) for k in redone)
    for f in FINGERS:
        theta = said["per_finger"][f]["theta_deg"]
        assert theta["n"] > 0 and theta["max"] < 1e-6, (f, theta)
    assert (tmp_path / "cmp" / "compare.html").stat().st_size > 0
    rows, timelines, _ = rrd_contents(tmp_path / "cmp" / "compare.rrd")
    assert "frame" in timelines
    for side, table in (("a", online), ("b", again)):  # a row of θ per frame where F2 was reconstructed
        assert rows[f"/{side}/theta_deg/F2"] == sum(table[k]["F2_ok"] == "1" for k in online), side
