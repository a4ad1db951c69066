"""Reading run folders: the frames.csv contract, empty cells, flags, missing frames, clear errors."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.runfolder import frame_columns, read_run, stage_labels, stages_from_marks
from kinematics.names import CHANNELS, FINGERS, PALM
from sim.synthetic_run import write_synthetic_run


def write_frames(path, rows, columns=None):
    columns = columns or frame_columns()
    path.mkdir(parents=True, exist_ok=True)
    with (path / "frames.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in columns})


def row(frame, t, theta=10.0, ok="1"):
    r = {"frame": frame, "time_s": t, "ok": ok, "failure": ""}
    for c in CHANNELS:
        r[f"{c}_pressure_kpa"] = 20.0
        r[f"{c}_setpoint_kpa"] = 25.0
    for f in FINGERS:
        r.update({f"{f}_theta_deg": theta, f"{f}_phi_deg": 1.0, f"{f}_tip_x_mm": 1.0, f"{f}_tip_y_mm": 2.0})
        r.update({f"{f}_tip_z_mm": 3.0, f"{f}_ok": ok})
    for p in PALM:
        r[f"{p}_phi_deg"] = 5.0
    return r


def test_contract_columns():
    cols = frame_columns()
    assert cols[:5] == ["frame", "time_s", "exposure_s", "ok", "failure"]
    assert "P3_setpoint_kpa" in cols and "F6_tip_z_mm" in cols and cols[-2:] == ["P3_phi_deg", "source"]
    assert "F6_residual_mm" in cols and "F6_views" in cols
    assert len(cols) == 5 + 2 * 9 + 8 * 6 + 3 + 1


def test_a_frames_table_without_exposure_times_reads_them_as_unknown(tmp_path):
    stamped = row(1, 0.1)
    stamped["exposure_s"] = 0.06
    write_frames(tmp_path / "new", [row(0, 0.0), stamped])
    assert np.isnan(read_run(tmp_path / "new").exposure_s[0])
    assert read_run(tmp_path / "new").exposure_s[1] == 0.06
    # a run folder of an older softhand, before the column
    write_frames(
        tmp_path / "old", [row(0, 0.0), row(1, 0.1)], [c for c in frame_columns() if c != "exposure_s"]
    )
    assert np.isnan(read_run(tmp_path / "old").exposure_s).all()


def test_empty_cells_and_flags(tmp_path):
    rows = [row(0, 0.0), row(1, 0.1, ok="true"), row(2, 0.2, ok="false")]
    rows[0]["F2_theta_deg"] = ""
    rows[1]["F3_ok"] = "0"  # a value in the cell, but the finger is not ok: not used
    write_frames(tmp_path, rows)
    run = read_run(tmp_path)
    assert math.isnan(run.theta_deg["F2"][0]) and run.theta_deg["F1"][0] == 10.0
    assert math.isnan(run.theta_deg["F3"][1]) and np.isnan(run.tips_mm["F3"][1]).all()
    assert run.ok.tolist() == [True, True, False]
    assert run.tips_mm["F1"][0].tolist() == [1.0, 2.0, 3.0]
    assert run.events == [] and run.samples is None and run.summary == {}


def test_missing_frames_are_inserted_as_failed(tmp_path):
    write_frames(tmp_path, [row(3, 0.3), row(0, 0.0), row(1, 0.1)])
    run = read_run(tmp_path)
    assert run.frame.tolist() == [0, 1, 2, 3]
    assert run.time_s == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert run.ok.tolist() == [True, True, False, True]
    assert run.failure[2] == "missing row" and math.isnan(run.theta_deg["F1"][2])


def test_missing_column_is_named(tmp_path):
    cols = [c for c in frame_columns() if c != "F4_phi_deg"]
    write_frames(tmp_path, [row(0, 0.0)], cols)
    with pytest.raises(AnalysisError, match="F4_phi_deg"):
        read_run(tmp_path)


def test_bad_cell_names_line_and_column(tmp_path):
    rows = [row(0, 0.0), row(1, 0.1)]
    rows[1]["F5_theta_deg"] = "twelve"
    write_frames(tmp_path, rows)
    with pytest.raises(AnalysisError, match=r"line 3, column F5_theta_deg"):
        read_run(tmp_path)


def test_bad_flag_and_duplicate_frame(tmp_path):
    write_frames(tmp_path, [row(0, 0.0, ok="yes")])
    with pytest.raises(AnalysisError, match="1/0 or true/false"):
        read_run(tmp_path)
    write_frames(tmp_path, [row(0, 0.0), row(0, 0.1)])
    with pytest.raises(AnalysisError, match="frame 0 appears twice"):
        read_run(tmp_path)


def test_not_a_run_folder(tmp_path):
    with pytest.raises(AnalysisError, match="does not exist"):
        read_run(tmp_path / "nope")
    tmp_path.joinpath("empty").mkdir()
    with pytest.raises(AnalysisError, match=r"frames\.csv does not exist"):
        read_run(tmp_path / "empty")


def test_bad_event_kind(tmp_path):
    write_frames(tmp_path, [row(0, 0.0), row(1, 0.1)])
    (tmp_path / "events.csv").write_text("time_s,kind,name,detail\n0.0,marker,grasp,\n")
    with pytest.raises(AnalysisError, match="kind 'marker'"):
        read_run(tmp_path)


def test_synthetic_run_reads_back(tmp_path):
    run = read_run(write_synthetic_run(tmp_path / "run", rrd=False))
    assert run.n_frames == 220
    assert [s.name for s in run.stages()] == ["rest", "grasp", "hold", "bidirectional", "release"]
    assert run.samples is not None and run.samples["F1_output"].size > run.n_frames
    assert run.summary["recording_id"] and 0.5 < run.summary["reconstruction_rate"] < 1.0
    assert not run.ok.all() and np.isnan(run.theta_deg["F1"]).any()


def test_stages_from_marks_and_labels():
    stages = stages_from_marks([(1.0, "grasp"), (3.0, "release"), (3.0, "dup")], 0.0, 5.0, "rest")
    assert [(s.name, s.start_s, s.end_s) for s in stages] == [
        ("rest", 0.0, 1.0),
        ("grasp", 1.0, 3.0),
        ("release", 3.0, 5.0),
    ]
    labels = stage_labels(np.array([0.0, 0.99, 1.0, 4.0, 5.0]), stages)
    assert labels.tolist() == ["rest", "rest", "grasp", "release", "release"]


def test_time_must_increase(tmp_path):
    write_frames(tmp_path, [row(0, 0.0), row(1, 0.1), row(2, 0.1)])
    with pytest.raises(AnalysisError, match="time_s must increase with frame, but frame 2"):
        read_run(tmp_path)


def test_mark_before_the_first_frame_names_the_first_stage():
    stages = stages_from_marks([(0.0, "approach"), (1.0, "grasp")], 0.02, 3.0, "rest")
    assert [(s.name, s.start_s) for s in stages] == [("approach", 0.02), ("grasp", 1.0)]
