"""A run folder cut off by a crash: told from a live one, said in one line each, its recording's footer checked."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

import hal
from analysis.errors import AnalysisError
from analysis.recovery import RUN_FILES, being_recorded, check_run_folder, footer_problem, lock_as_writer
from controller.events import RunnerState
from controller.recorder import Recorder

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")


def _recording_open(path: Path) -> rr.RecordingStream:
    """A recording written to ``path`` and not closed yet: the file has no footer, as after a SIGKILL."""
    rec = rr.RecordingStream("softhand", recording_id="r1")
    rec.save(str(path))
    for k in range(50):
        rec.set_time("time", duration=k * 0.01)
        rec.log("rig/pressure_kpa/F1", rr.Scalars(float(k)))
    rec.flush(timeout_sec=10.0)
    return rec


def test_a_recording_without_its_footer_is_found(tmp_path):
    rec = _recording_open(tmp_path / "live.rrd")
    try:
        shutil.copy(tmp_path / "live.rrd", tmp_path / "cut.rrd")  # what a crash leaves
    finally:
        rec.disconnect()
    assert footer_problem(tmp_path / "cut.rrd") == "no footer"
    assert footer_problem(tmp_path / "live.rrd") == ""  # closed: the footer is there
    data = (tmp_path / "cut.rrd").read_bytes()
    (tmp_path / "half.rrd").write_bytes(data[: len(data) - 100])  # the last message cut in half
    assert footer_problem(tmp_path / "half.rrd") == "no footer and its last message cut short"
    (tmp_path / "empty.rrd").write_bytes(b"")
    assert footer_problem(tmp_path / "empty.rrd").startswith("unreadable (")


def test_a_cut_off_folder_is_said_and_its_missing_files_named(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "frames.csv").write_text("frame\n", encoding="utf-8")
    (run / "summary.json").write_text(json.dumps({"complete": False}), encoding="utf-8")
    notes = check_run_folder(run, repair=False)
    assert len(notes) == 2, notes
    missing = [n for n in RUN_FILES if n not in ("frames.csv", "summary.json")]
    assert notes[0].startswith(f"{run}: missing {', '.join(missing)} ")
    assert "cut off: summary.json still says complete: false" in notes[1]
    (run / "summary.json").write_text(json.dumps({"complete": True}), encoding="utf-8")
    assert len(check_run_folder(run, repair=False)) == 1  # only the missing files now


def test_a_live_folder_is_not_taken_for_a_crashed_one(tmp_path):
    rec = Recorder(tmp_path / "run", rig=RIG, flush_interval_s=0.05).open()
    try:
        v = np.zeros(9)
        rec.sample(0, 0.0, RunnerState.RUNNING, v, v, v)
        assert being_recorded(tmp_path / "run")
        notes = check_run_folder(tmp_path / "run")  # complete false and no footer yet: but it is live
        assert len(notes) == 1 and "still being recorded" in notes[0], notes
        assert not (tmp_path / "run" / "trial.rrd.partial").exists()
    finally:
        rec.close({"final_state": "done"})
    # closed: the lock is gone only after the footer and the summary are written
    assert not being_recorded(tmp_path / "run")
    assert footer_problem(tmp_path / "run" / "trial.rrd") == ""
    notes = check_run_folder(tmp_path / "run", repair=False)
    assert len(notes) == 1 and "missing trial.toml " in notes[0], notes  # no trial was given here


def test_one_writer_per_folder(tmp_path):
    with (tmp_path / "samples.csv").open("wb") as first, (tmp_path / "samples.csv").open("ab") as second:
        lock_as_writer(first)
        with pytest.raises(AnalysisError, match="another recorder is writing this run folder"):
            lock_as_writer(second)
