"""The recorder: rows are whole and on disk after each flush, the summary says what happened."""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

import hal
from analysis.runfolder import read_events, read_samples
from controller.events import RunnerState
from controller.online import OnlineReconstruction
from controller.recorder import Recorder, sample_columns
from controller.sync import SampleHistory
from hal.camera import CameraEnded, Frame
from kinematics.model import HandConfig
from kinematics.names import CHANNELS, FINGERS, PALM
from tests.polling import poll
from vision.frame_record import FingerResult, FrameRecord, frame_columns, frame_row, frames_table

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")


def test_columns_follow_the_contract():
    cols = frame_columns()
    assert cols[:5] == ["frame", "time_s", "exposure_s", "ok", "failure"]
    assert len(cols) == 5 + 2 * len(CHANNELS) + 8 * len(FINGERS) + len(PALM) + 1
    assert cols[-1] == "source" and cols[cols.index("F1_ok") + 1 : cols.index("F2_theta_deg")] == [
        "F1_residual_mm",
        "F1_views",
    ]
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
        assert partial["complete"] is False and partial["outcome"] == "running"
    finally:
        rec.close({"final_state": "done"})
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["complete"] and summary["outcome"] == "done" and summary["counts"]["samples"] == 500
    assert summary["faults"] == [{"time_s": 0.2, "reason": "over-pressure on F1"}]
    assert summary["rig"]["name"] == RIG.name and summary["versions"]["numpy"]


def test_a_frame_is_captured_at_its_exposure_where_stamped_else_at_its_arrival():
    record = FrameRecord.failed(0, "test")
    record.time_s = 1.25
    assert record.capture_s == 1.25
    record.exposure_s = 1.125
    assert record.capture_s == 1.125
    row = dict(zip(frame_columns(), frame_row(record), strict=True))
    assert row["time_s"] == "1.250000" and row["exposure_s"] == "1.125000"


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


def _record(frame: int, time_s: float) -> FrameRecord:
    """A reconstruction as the pipeline gives it: F1-F4 ok, F5 measured but not mapped, F6 not found,
    P3 unknown."""
    fingers = {}
    for i, f in enumerate(FINGERS[:4]):
        tip = np.array([10.0 + i, -20.5 + i, 101.25 + 0.0001 * i])
        fingers[f] = FingerResult(
            f, True, 0.3 + 0.1 * i, -0.05 * i, tip, tip, None, None, 0.2, 0.1, 0.9, ("top",)
        )
    tip5 = np.array([30.0, 1.0 / 3.0, 80.0])
    fingers["F5"] = FingerResult(
        "F5",
        False,
        math.nan,
        math.nan,
        tip5,
        np.full(3, np.nan),
        None,
        None,
        4.0,
        0.5,
        0.0,
        ("top", "left"),
        "residual 4.0 mm over the limit",
    )
    fingers["F6"] = FingerResult.missing("F6", "fingertip not found in two views that agree")
    theta = np.array([fingers[f].theta for f in FINGERS])
    phi = np.array([fingers[f].phi for f in FINGERS])
    palm = np.array([0.1, 0.2, np.nan])
    failure = "F5: residual 4.0 mm over the limit; F6: fingertip not found in two views that agree"
    record = FrameRecord(frame, False, failure, HandConfig(palm, phi, theta), fingers, np.isfinite(palm))
    record.time_s = time_s
    return record


def _frames_csv(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def test_online_and_offline_rows_are_identical(tmp_path):
    """The recorder (online) and softhand reconstruct (offline: frames_table + frame_row, as its loop does)
    write the same bytes for the same reconstruction; the angles are the pose's, in degrees."""
    records = [_record(k, k / 30.0) for k in range(3)]
    rec = Recorder(tmp_path / "run", rrd=False).open()
    for r in records:
        rec.frame(r)
    rec.close()
    offline = io.StringIO(newline="")
    writer = frames_table(offline)
    for r in records:
        writer.writerow(frame_row(r))
    online = _frames_csv(tmp_path / "run" / "frames.csv")
    assert online == offline.getvalue().splitlines()
    row = dict(zip(frame_columns(), online[2].split(","), strict=True))
    assert row["frame"] == "1" and row["time_s"] == "0.033333" and row["ok"] == "0"
    # each finger's quality: its residual (mm) and how many views saw it; none for a finger never found
    assert (row["F1_residual_mm"], row["F1_views"]) == ("0.200", "1")
    assert (row["F5_residual_mm"], row["F5_views"]) == ("4.000", "2")
    assert (row["F6_residual_mm"], row["F6_views"], row["source"]) == ("", "", "")
    assert (
        row["F2_theta_deg"] == f"{math.degrees(0.4):.6f}" and row["P1_phi_deg"] == f"{math.degrees(0.1):.6f}"
    )
    assert row["F5_theta_deg"] == "" and row["F5_tip_y_mm"] == "0.333" and row["F5_ok"] == "0"  # measured tip
    assert row["F6_tip_x_mm"] == "" and row["P3_phi_deg"] == "" and row["F1_pressure_kpa"] == ""


def test_rows_come_out_in_frame_order(tmp_path):
    """Frames that complete out of order (a dropped frame written before the one in work) are written in
    frame order; a frame that never comes holds the rest back no longer than the window."""
    rec = Recorder(tmp_path / "run", rrd=False, flush_interval_s=0.02, reorder_window_s=1.0).open()
    path = tmp_path / "run" / "frames.csv"
    try:
        for k in range(6):
            rec.expect(k)
        for k in (2, 1, 5):
            rec.frame(_record(k, k / 30.0))
        time.sleep(0.2)
        assert len(_frames_csv(path)) == 1  # all wait for frame 0
        rec.frame(_record(0, 0.0))
        assert poll(lambda: len(_frames_csv(path)) == 4)  # 0, 1, 2; 5 waits for 3 and 4
        rec.frame(_record(3, 0.1))
        assert poll(lambda: len(_frames_csv(path)) == 5)
        time.sleep(0.1)
        assert [line.split(",")[0] for line in _frames_csv(path)[1:]] == ["0", "1", "2", "3"]
        # 4 never comes: 5 goes once it has waited the window
        assert poll(lambda: len(_frames_csv(path)) == 6, timeout_s=3.0)
    finally:
        rec.close()
    assert [line.split(",")[0] for line in _frames_csv(path)[1:]] == ["0", "1", "2", "3", "5"]


class _Camera:
    """Frames as fast as asked, then the end."""

    def __init__(self, n: int) -> None:
        self.n, self.k = n, 0

    def read(self, timeout_s: float | None = None) -> Frame:
        if self.k >= self.n:
            time.sleep(0.05)
            raise CameraEnded("end")
        self.k += 1
        time.sleep(0.005)
        return Frame(self.k - 1, time.monotonic_ns(), np.zeros((4, 4, 3), np.uint8))


class _SlowReconstructor:
    calib = None

    def reconstruct(self, image: np.ndarray, index: int | None = None) -> FrameRecord:
        time.sleep(0.03)  # slower than the camera: the queue drops frames while one is in work
        return _record(index or 0, 0.0)


def test_online_frames_dropped_while_one_is_in_work_keep_frame_order(tmp_path):
    history = SampleHistory()
    now = time.monotonic_ns()
    for k in range(-50, 400):  # the control loop's cycles around the frames
        history.append(now + k * 10_000_000, np.full(9, 1.0), np.full(9, 2.0))
    online = OnlineReconstruction(_Camera(20), _SlowReconstructor(), history, lambda r: None, queue_size=1)
    rec = Recorder(tmp_path / "run", rrd=False, flush_interval_s=0.01).open()
    online.start()
    online.activate(rec, now)
    assert poll(lambda: online.stats.frames == 20, timeout_s=10.0)
    online.deactivate()
    online.stop()
    rec.close()
    frames = [int(line.split(",")[0]) for line in _frames_csv(tmp_path / "run" / "frames.csv")[1:]]
    assert online.stats.dropped > 0
    assert frames == list(range(20))


def test_flushes_keep_a_fixed_schedule_from_the_start():
    from controller.recorder import next_flush

    # a drain that ends at 0.27 s on a 0.2 s schedule: the next flush is at 0.4 s, not 0.47 s
    assert next_flush(10.0, 0.2, 10.27) == pytest.approx(10.4)
    assert next_flush(10.0, 0.2, 10.0) == pytest.approx(10.2)
    # a drain that overran two periods skips to the next slot instead of flushing twice at once
    assert next_flush(10.0, 0.2, 10.65) == pytest.approx(10.8)


def test_the_tables_are_on_disk_before_rerun_gets_the_batch(tmp_path, monkeypatch):
    seen: list[int] = []

    def log_samples(self, samples):
        # what samples.csv holds, on disk, at the moment rerun is handed this batch
        seen.append(len((tmp_path / "run" / "samples.csv").read_text().splitlines()) - 1)

    monkeypatch.setattr(Recorder, "_log_samples", log_samples)
    rec = Recorder(tmp_path / "run", rig=RIG, flush_interval_s=60.0).open()
    for k in range(20):
        v = np.full(9, float(k))
        rec.sample(k, k / 100, RunnerState.RUNNING, v, v, v)
    rec.close()
    assert seen and seen[0] == 20, f"rerun got the batch before the CSV held it: {seen}"


def test_the_trial_clock_reaches_the_summary_while_it_runs(tmp_path):
    # the trial's time zero on the machine's monotonic clock: another process's log (the simulator's, a
    # device's) lines up with time_s through it, also after a crash, so it is written as soon as known
    t0 = time.monotonic_ns()
    rec = Recorder(tmp_path / "run", rig=RIG, flush_interval_s=0.05, rrd=False).open()
    try:
        rec.event((time.monotonic_ns() - t0) / 1e9, "state", "running", "started")
        v = np.zeros(9)
        for k in range(5):
            rec.sample(k, (time.monotonic_ns() - t0) / 1e9, RunnerState.RUNNING, v, v, v)
        handed_over = time.monotonic_ns()

        def written():
            return json.loads((tmp_path / "run" / "summary.json").read_text()).get("clock")

        assert poll(written)
        clock = written()
        # an upper bound of the true time zero, and never later than the records handed over
        assert clock["source"] == "time.monotonic_ns" and t0 <= clock["time_zero_ns"] <= handed_over
    finally:
        rec.close({"final_state": "done"})
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["clock"]["time_zero_ns"] >= t0


def test_the_writer_flushes_twice_per_promised_interval(tmp_path, monkeypatch):
    # a kill just before a flush also loses the cycle in flight and the batch being written: the half left
    # over keeps the promise (flush_interval_s) whole
    import controller.recorder as recorder_module

    periods: list[float] = []

    def spy(start, period, now):
        periods.append(period)
        return start + 3600.0  # no drain until close

    monkeypatch.setattr(recorder_module, "next_flush", spy)
    rec = Recorder(tmp_path / "run", rig=RIG, flush_interval_s=0.2, rrd=False).open()
    assert poll(lambda: periods)
    rec.close()
    assert periods[0] == pytest.approx(0.1)


def test_dropped_and_failed_frames_are_counted_apart(tmp_path):
    """A frame the reconstruction never took (busy) is dropped; one it took and found no pose for failed."""
    rec = Recorder(tmp_path / "run", rrd=False).open()
    rec.frame(FrameRecord.failed(0, "dropped: reconstruction busy (frame queue full)"))
    rec.frame(_record(1, 1 / 30))  # reconstructed, F5 and F6 not ok: no pose
    rec.frame(FrameRecord.failed(2, "dropped: the trial ended before it was reconstructed"))
    rec.frame(FrameRecord.failed(3, "no usable image"))
    rec.close()
    counts = json.loads((tmp_path / "run" / "summary.json").read_text())["counts"]
    assert (counts["frames"], counts["reconstructed"], counts["dropped"], counts["failed"]) == (4, 0, 2, 2)
