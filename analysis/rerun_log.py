"""The analysis series, logged beside the run's recording as ``analysis.rrd``.

The file uses the run's application id and recording id (read from ``trial.rrd`` itself when it is there,
else from summary.json), so the rerun viewer merges ``trial.rrd`` and ``analysis.rrd`` into one recording:
``rerun trial.rrd analysis.rrd``. Timelines as in the recording: ``time`` (duration since trial start) and
``frame`` (camera frame index). Entities live under ``analysis/``; frames without a value are not logged
(a gap, not a zero).
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from analysis.result import AnalysisResult

DEFAULT_APPLICATION_ID = "softhand"


def recording_identity(run_dir: Path, summary: dict) -> tuple[str, str, str]:
    """(application_id, recording_id, note) the analysis file must carry to merge with the run's recording."""
    trial = run_dir / "trial.rrd"
    rec_id = summary.get("recording_id")
    app_id = summary.get("application_id") or DEFAULT_APPLICATION_ID
    if trial.exists():
        try:
            entries = RrdReader(trial).recordings()
        except Exception as exc:  # rerun raises its own error types; the report must not depend on them
            entries = []
            unreadable = f"rerun cannot read {trial} ({exc}); ids taken from summary.json"
        else:
            unreadable = ""
        if entries:
            e = entries[0]
            note = ""
            if rec_id and rec_id != e.recording_id:
                note = (
                    f"summary.json recording_id {rec_id} differs from trial.rrd's {e.recording_id}; "
                    "used trial.rrd's"
                )
            return e.application_id, e.recording_id, note
    else:
        unreadable = "no trial.rrd; ids taken from summary.json"
    if rec_id:
        return app_id, str(rec_id), unreadable
    return app_id, str(uuid.uuid4()), "no recording id in summary.json: analysis.rrd has its own recording"


def _scalars(
    rec: rr.RecordingStream, entity: str, time_s: np.ndarray, frames: np.ndarray | None, values
) -> None:
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(values) & np.isfinite(time_s)
    if not ok.any():
        return
    indexes = [rr.TimeColumn("time", duration=time_s[ok])]
    if frames is not None:
        indexes.append(rr.TimeColumn("frame", sequence=frames[ok]))
    rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values[ok]))


def write_analysis_rrd(result: AnalysisResult, path: Path | None = None) -> Path:
    """Write ``analysis.rrd`` into the run folder (or ``path``) and return its path."""
    run = result.run
    path = path or run.path / "analysis.rrd"
    app_id, rec_id, note = recording_identity(run.path, run.summary)
    if result.recording_id is not None:
        rec_id = result.recording_id  # the id the report names
    rec = rr.RecordingStream(app_id, recording_id=rec_id)
    rec.save(path)
    t, fr = run.time_s, run.frame
    for name, sm in result.smoothed.items():
        key = "theta_deg" if name.startswith("F") else "phi_deg"
        _scalars(rec, f"analysis/smoothed/{name}/{key}", t, fr, sm.values)
    eff = result.efficacy
    for name in ("Q_S", "Q_B", "Q", "Q_total"):
        _scalars(rec, f"analysis/efficacy/{name}", t, fr, getattr(eff, name))
    _scalars(rec, "analysis/efficacy/s", t, fr, eff.s)
    h = result.human
    if h is not None:
        # Human series are placed on the run's clock through the stage alignment.
        ht = h.alignment.robot_time(h.alignment.human_tau(h.seq.time_s))
        for finger, sm in h.bending.items():
            _scalars(rec, f"analysis/human/{finger}/bending_deg", ht, None, sm.values)
        if h.efficacy is not None:
            _scalars(rec, "analysis/human/efficacy/Q_S", ht, None, h.efficacy.Q_S)
        st = h.alignment.robot_time(h.sliding_tau)
        for finger, r in h.sliding.items():
            _scalars(rec, f"analysis/correlation/sliding/{finger}", st, None, r)
    for stage in result.stages:
        rec.set_time("time", duration=stage.start_s)
        rec.log("analysis/stages", rr.TextLog(f"stage {stage.name} starts", level="INFO"))
    if note:
        rec.log("analysis/notes", rr.TextLog(note, level="WARN"), static=True)
    if result.report_md.exists():
        rec.log(
            "analysis/report",
            rr.TextDocument(result.report_md.read_text(encoding="utf-8"), media_type="text/markdown"),
            static=True,
        )
    rec.flush()
    rec.disconnect()
    return path
