"""The frame's detections in the recording (vision.rerun_log.FrameLogger), read back with rerun's reader:
each view's detections at their composite-frame pixels, and each labelled tip projected into every view
that saw it, tip by tip and view by view, with its finger's label."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from kinematics.names import FINGERS
from vision.calib import load_calib, pinhole_calib_path
from vision.detect import Detections, TipDetection, ViewDetections
from vision.frame_record import FrameRecord
from vision.rerun_log import FrameLogger, open_recording
from vision.transmit import Tip3D

CALIB = load_calib(pinhole_calib_path())


def _record() -> FrameRecord:
    rng = np.random.default_rng(5)
    views = {}
    for k, name in enumerate(CALIB.views):
        uv = rng.uniform(20.0, 200.0, (k + 1, 2))  # a different number of detections in each view
        views[name] = ViewDetections(name, [TipDetection(p, 0.8, 300.0) for p in uv])
    names = list(CALIB.views)
    tips = {
        f: Tip3D(
            f,
            np.array([10.0 * i, 5.0 - i, 120.0 + 3 * i]),
            {names[i % 5]: 0, names[(i + 2) % 5]: 0},
            0.1,
            np.ones(3),
        )
        for i, f in enumerate(FINGERS[:4])
    }
    record = FrameRecord.failed(7, "F5: fingertip not found in two views that agree")
    record.detections, record.tips, record.time_s = Detections(views), tips, 0.25
    return record


def _points(path: Path, entity: str) -> tuple[np.ndarray, list[str]]:
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            positions = np.array(batch.column("Points2D:positions").to_pylist()[0], float)
            labels = (
                batch.column("Points2D:labels").to_pylist()[0]
                if "Points2D:labels" in batch.schema.names
                else []
            )
            return positions, labels
    raise AssertionError(f"no {entity} in the recording")


@pytest.mark.timeout(60)
def test_detections_and_labelled_tips_at_their_composite_pixels(tmp_path: Path) -> None:
    record = _record()
    rec = open_recording(tmp_path / "f.rrd", calib=CALIB, recording_id="frame-log")
    FrameLogger(rec, CALIB).log(record)
    rec.flush(timeout_sec=10.0)
    rec.disconnect()
    every = []
    for name, vd in record.detections.views.items():
        view = CALIB.views[name]
        want = np.array([view.to_composite(t.uv) for t in vd.tips])  # tip by tip, as a reader would
        got, _ = _points(tmp_path / "f.rrd", f"/camera/views/{name}/tips")
        np.testing.assert_allclose(got, want, atol=1e-3)  # rerun keeps positions as float32
        every.append(want)
    got, _ = _points(tmp_path / "f.rrd", "/camera/tips")
    np.testing.assert_allclose(got, np.vstack(every), atol=1e-3)
    want, names = [], []
    for f, tip in record.tips.items():
        for name in tip.views:
            view = CALIB.views[name]
            want.append(view.to_composite(view.project(tip.position)))
            names.append(f)
    got, labels = _points(tmp_path / "f.rrd", "/camera/labelled")
    np.testing.assert_allclose(got, np.array(want), atol=1e-3)
    assert labels == names
