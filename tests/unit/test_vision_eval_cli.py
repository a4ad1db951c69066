"""``softhand eval-vision --json``: the figures a reader relies on, from a real (small) evaluation."""

from __future__ import annotations

import json

import pytest

from softhand.cli import main


@pytest.mark.timeout(60)
def test_eval_vision_json_has_the_promised_keys(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTHAND_CACHE", str(tmp_path))
    assert main(["eval-vision", "--frames", "6", "--seed", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 6
    assert 0.0 <= report["reconstruction_rate"] <= 1.0
    for key in ("bending_error_deg", "tip_error_mm", "deflection_error_deg", "palm_error_deg"):
        assert set(report[key]) >= {"median", "p95"}
    assert set(report["per_finger"]) == {"F1", "F2", "F3", "F4", "F5", "F6"}
    assert report["per_finger"]["F1"]["bending_error_deg"]["median"] is not None
    assert "all six fingers" in report["definition"]
    assert report["bending_error_deg"]["median"] < 2.0


def test_eval_vision_refuses_zero_frames(capsys):
    assert main(["eval-vision", "--frames", "0"]) == 2
    assert "--frames must be positive" in capsys.readouterr().err
