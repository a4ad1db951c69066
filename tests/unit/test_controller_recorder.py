"""The recorder: rows are whole and on disk after each flush, the summary says what happened."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

import hal
from analysis.runfolder import read_events, read_samples
from controller.events import RunnerState
from controller.recorder import Recorder, frame_columns, sample_columns
from kinematics.names import CHANNELS, FINGERS, PALM

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")


def poll(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_columns_follow_the_contract():
    cols = frame_columns()
    assert cols[:4] == ["frame", "time_s", "ok", "failure"]
    assert len(cols) == 4 + 2 * len(CHANNELS) + 6 * len(FINGERS) + len(PALM)
    assert sample_columns()[:6] == [
        "cycle",
        "time_s",
        "state",
        "F1_setpoint_kpa",
        "F1_pressure_kpa",
        "F1_output",
    ]


def test_rows_reach_the_disk_whole_before_close(tmp_path):
    rec = Recorder(tmp_path / "run", rig=RIG, flush_interval_s=0.05, rrd=False).open()
    try:
        for k in range(500):
            v = np.full(9, float(k))
            rec.sample(k, k / 100, RunnerState.RUNNING, v, v + 0.5, v)
        rec.event(0.1, "mark", "grasp", "step 1")
        rec.event(0.2, "fault", "F1", "over-pressure on F1")
        path = tmp_path / "run" / "samples.csv"
        # still open: what a crash would leave after the next flush
        assert poll(lambda: len(path.read_text().splitlines()) == 501)
        assert poll(lambda: len((tmp_path / "run" / "events.csv").read_text().splitlines()) == 3)
        lines = path.read_text().splitlines()
        assert all(len(line.split(",")) == len(sample_columns()) for line in lines)
        samples = read_samples(tmp_path / "run" / "samples.csv")
        np.testing.assert_allclose(samples["P3_pressure_kpa"][-1], 499.5)
        assert [e.kind for e in read_events(tmp_path / "run" / "events.csv")] == ["mark", "fault"]
        partial = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert partial["complete"] is False
    finally:
        rec.close({"final_state": "done"})
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["complete"] and summary["counts"]["samples"] == 500
    assert summary["faults"] == [{"time_s": 0.2, "reason": "over-pressure on F1"}]
    assert summary["rig"]["name"] == RIG.name and summary["versions"]["numpy"]


def test_missing_values_are_empty_cells(tmp_path):
    rec = Recorder(tmp_path / "run", rig=RIG, rrd=False).open()
    rec.sample(0, 0.0, RunnerState.FAULT, np.zeros(9), np.full(9, np.nan), np.zeros(9))
    rec.close()
    row = (tmp_path / "run" / "samples.csv").read_text().splitlines()[1].split(",")
    assert row[2] == "fault" and row[4] == "" and row[3] == "0.000"


def test_unknown_event_kind_is_refused(tmp_path):
    rec = Recorder(tmp_path / "run", rrd=False).open()
    with pytest.raises(ValueError, match="event kind"):
        rec.event(0.0, "gossip", "x")
    rec.close()
