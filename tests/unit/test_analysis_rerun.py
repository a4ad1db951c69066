"""Which recording analysis.rrd joins: trial.rrd's ids first, summary.json's as the fallback."""

from __future__ import annotations

import rerun as rr

from analysis.rerun_log import recording_identity


def _trial(path, app, rec_id):
    rec = rr.RecordingStream(app, recording_id=rec_id)
    rec.save(path)
    rec.log("x", rr.Scalars(1.0))
    rec.flush()
    rec.disconnect()


def test_ids_come_from_trial_rrd(tmp_path):
    _trial(tmp_path / "trial.rrd", "rigapp", "rec-1")
    assert recording_identity(tmp_path, {"recording_id": "rec-1"}) == ("rigapp", "rec-1", "")
    app, rec, note = recording_identity(tmp_path, {"recording_id": "other"})
    assert (app, rec) == ("rigapp", "rec-1") and "differs" in note


def test_fallbacks(tmp_path):
    assert recording_identity(tmp_path, {"recording_id": "r2", "application_id": "a2"})[:2] == ("a2", "r2")
    assert "no trial.rrd" in recording_identity(tmp_path, {"recording_id": "r2"})[2]
    (tmp_path / "trial.rrd").write_bytes(b"not a recording")
    app, rec, note = recording_identity(tmp_path, {"recording_id": "r3"})
    assert (app, rec) == ("softhand", "r3") and "cannot read" in note
    _, rec, note = recording_identity(tmp_path / "nowhere", {})
    assert rec and "own recording" in note
