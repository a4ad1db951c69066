"""summary.json is assembled in one place: its keys in order, numpy and paths written as JSON, read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import hal
from controller.events import RunnerState
from controller.summary import build_summary, read_summary, run_figures, write_summary

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")
STATS = {
    "cycles": 10,
    "late_cycles": 0,
    "overruns": 0,
    "within_1ms": 1.0,
    "lateness_p99_ms": 0.1,
    "link": {"transactions": 20},
    "rate_hz": 100.0,
}


def test_summary_keys_and_values_round_trip(tmp_path):
    extra = run_figures(state=RunnerState.DONE, fault_reason=None, duration_s=0.1, rate_hz=100.0, stats=STATS)
    extra["array"] = np.arange(3)
    extra["path"] = tmp_path
    summary = build_summary(
        complete=True,
        application_id="softhand",
        recording_id="r",
        started_wall=0.0,
        trial=None,
        rig=RIG,
        counts={"samples": 10, "frames": 4, "reconstructed": 3, "events": 2, "flushes": 1},
        faults=[],
        extra=extra,
    )
    write_summary(tmp_path, summary)
    back = read_summary(tmp_path)
    assert list(back) == [
        "complete",
        "outcome",
        "application_id",
        "recording_id",
        "started",
        "trial",
        "rig",
        "versions",
        "counts",
        "reconstruction_rate",
        "faults",
        "final_state",
        "fault_reason",
        "duration_s",
        "rate_hz",
        "loop",
        "link",
        "camera",
        "array",
        "path",
    ]
    # what the recorder did not count reads 0; frames = reconstructed + dropped + failed
    assert back["counts"] == {
        "samples": 10,
        "frames": 4,
        "reconstructed": 3,
        "dropped": 0,
        "failed": 0,
        "events": 2,
    }
    assert back["reconstruction_rate"] == 0.75 and back["final_state"] == "done" and back["camera"] is None
    assert back["outcome"] == "done"  # what became of the trial; `complete` only says the file is final
    assert back["array"] == [0, 1, 2] and back["path"] == str(tmp_path)
    assert back["rig"]["name"] == RIG.name and "python" in back["versions"]
    assert not (tmp_path / "summary.json.tmp").exists()
