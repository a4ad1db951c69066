"""The frames dropped online, reconstructed afterwards from a run's stored stream (``softhand identify``'s
frames table): each dropped frame gets its pose and its exposure, every other row stays as it was, and the
run's own frames.csv is not touched."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from analysis.runfolder import read_run
from batch.dropped import fill_dropped
from batch.errors import BatchError
from kinematics.names import FINGERS
from sim.raw_run import write_raw_run
from vision.frame_record import FrameRecord, frame_row, frames_table

pytestmark = pytest.mark.system


def _frames_csv(run: Path, failures: list[str]) -> None:
    with (run / "frames.csv").open("w", newline="", encoding="utf-8") as fh:
        rows = frames_table(fh)
        for k, why in enumerate(failures):
            record = FrameRecord.failed(k, why)
            record.time_s = k / 30.0
            rows.writerow(frame_row(record))


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.timeout(120)
def test_dropped_frames_get_their_pose_and_exposure_and_the_rest_stays(tmp_path: Path) -> None:
    run = tmp_path / "run"
    poses = write_raw_run(run, 4, seed=3, exposure_lag_s=0.05)
    # frame 0 a failure of the reconstruction itself (kept), 1 and 3 dropped while it was busy, 2 dropped
    # too but its bytes corrupt in the stream (it keeps its row)
    failures = ["no pose: too few views", "dropped: reconstruction busy (frame queue full)"] * 2
    failures[2] = "dropped: reconstruction busy (frame queue full)"
    _frames_csv(run, failures)
    stream = run / "camera" / "stream.mjpeg"
    index = _rows(run / "camera" / "index.csv")
    data = bytearray(stream.read_bytes())
    at = int(index[2]["offset"])
    data[at : at + 2] = b"\x00\x00"  # frame 2's JPEG start marker gone: it does not decode
    stream.write_bytes(bytes(data))
    before = (run / "frames.csv").read_bytes()
    progress: list[tuple[int, int]] = []

    out = fill_dropped(run, run / "identify" / "frames.csv", lambda n, t: progress.append((n, t)))

    assert (run / "frames.csv").read_bytes() == before
    assert (out.frames, out.dropped, out.reconstructed) == (4, 3, 2) and progress[-1] == (3, 3)
    rows = _rows(out.path)
    old = _rows(run / "frames.csv")
    assert rows[0] == old[0] and rows[2] == old[2]
    filled = read_run(run, out.path)
    for k in (1, 3):
        assert filled.ok[k], rows[k]["failure"]
        assert filled.exposure_s[k] == pytest.approx(k / 30.0 - 0.05, abs=1e-6)
        truth = np.degrees(poses[k].theta)
        got = np.array([filled.theta_deg[f][k] for f in FINGERS])
        assert np.nanmedian(np.abs(got - truth)) < 2.0
    assert out.with_pose == 2


@pytest.mark.timeout(30)
def test_a_run_without_a_stored_stream_is_a_clear_error(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    _frames_csv(run, ["dropped: reconstruction busy (frame queue full)"])
    with pytest.raises(BatchError, match=r"no stored camera stream"):
        fill_dropped(run, tmp_path / "out.csv")
