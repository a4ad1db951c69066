"""softhand compare's figures on frames.csv files written by the one row writer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from batch.compare import compare
from batch.compare_report import markdown
from batch.errors import BatchError
from kinematics.model import HandConfig
from kinematics.names import FINGERS, PALM
from vision.frame_record import FingerResult, FrameRecord, frame_row, frames_table


def _record(frame: int, theta_deg: list[float], phi_deg: float = 30.0, ok: bool = True) -> FrameRecord:
    if not ok:
        return FrameRecord.failed(frame, "no tips")
    config = HandConfig(np.zeros(len(PALM)), np.full(6, math.radians(phi_deg)), np.radians(theta_deg))
    fingers = {
        f: FingerResult(
            f,
            True,
            math.radians(theta_deg[i]),
            math.radians(phi_deg),
            np.zeros(3),
            np.zeros(3),
            None,
            None,
            0.0,
            0.0,
            1.0,
            ("top",),
        )
        for i, f in enumerate(FINGERS)
    }
    return FrameRecord(frame, True, "", config, fingers, np.ones(len(PALM), bool))


def _write(path: Path, records: list[FrameRecord]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = frames_table(fh)
        for r in records:
            w.writerow(frame_row(r))
    return path


def test_differences_transitions_and_the_largest_change(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.csv", [_record(k, [10.0 + k] * 6) for k in range(5)])
    b_records = [_record(k, [10.0 + k] * 6) for k in range(5)]
    b_records[2] = _record(2, [12.0, 12.0, 12.0, 12.0, 12.0, 15.5])  # F6 +3.5°
    b_records[3] = _record(3, [], ok=False)
    b = _write(tmp_path / "b.csv", [*b_records, _record(9, [1.0] * 6)])
    c = compare(a, b)
    s = c.summary()
    assert s["frames_compared"] == 5 and s["only_in_b"] == 1
    assert s["ok_to_failed"] == [3] and s["failed_to_ok"] == []
    assert s["per_finger"]["F6"]["theta_deg"]["max"] == pytest.approx(3.5)
    assert s["per_finger"]["F1"]["theta_deg"]["max"] == pytest.approx(0.0)
    assert s["largest_changes"][0] == {
        "frame": 2,
        "finger": "F6",
        "theta_a_deg": 12.0,
        "theta_b_deg": 15.5,
        "d_theta_deg": pytest.approx(3.5),
    }
    assert "| F6 | 4 |" in markdown(c, None)


def test_phi_is_compared_only_where_both_bend(tmp_path: Path) -> None:
    a = _write(
        tmp_path / "a.csv", [_record(0, [1.0] * 6, phi_deg=170.0), _record(1, [20.0] * 6, phi_deg=179.0)]
    )
    b = _write(
        tmp_path / "b.csv", [_record(0, [1.0] * 6, phi_deg=-20.0), _record(1, [20.0] * 6, phi_deg=-179.0)]
    )
    phi = compare(a, b).summary()["per_finger"]["F1"]["phi_deg"]
    assert phi["n"] == 1 and phi["max"] == pytest.approx(2.0)  # across ±180°, and frame 0 (θ 1°) left out


def test_files_of_different_frames_are_refused(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.csv", [_record(0, [1.0] * 6)])
    b = _write(tmp_path / "b.csv", [_record(5, [1.0] * 6)])
    with pytest.raises(BatchError, match=r"no frame numbers in common"):
        compare(a, b)
    with pytest.raises(BatchError, match=r"no frames\.csv"):
        compare(tmp_path, b)
