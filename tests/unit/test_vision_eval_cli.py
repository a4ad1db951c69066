"""``softhand eval-vision --json``: the figures a reader relies on, from a real (small) evaluation."""

from __future__ import annotations

import json

import pytest

from softhand.cli import main


@pytest.mark.timeout(60)
def test_eval_vision_json_has_the_promised_keys(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTHAND_CACHE", str(tmp_path))
    assert main(["eval-vision", "--frames", "6", "--seed", "2", "--camera", "ortho", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 6
    assert 0.0 <= report["reconstruction_rate"] <= 1.0
    for key in ("bending_error_deg", "tip_error_mm", "deflection_error_deg", "palm_error_deg"):
        assert set(report[key]) >= {"median", "p95"}
    assert set(report["per_finger"]) == {"F1", "F2", "F3", "F4", "F5", "F6"}
    assert report["per_finger"]["F1"]["bending_error_deg"]["median"] is not None
    assert "all six fingers" in report["definition"]
    assert report["bending_error_deg"]["median"] < 2.0
    assert report["camera_models"] == ["orthographic"] and "also" not in report


@pytest.mark.timeout(60)
def test_eval_vision_pinhole_prints_the_orthographic_model_on_the_same_frames(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTHAND_CACHE", str(tmp_path))
    assert main(["eval-vision", "--frames", "3", "--seed", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["camera_models"] == ["pinhole"] and report["calib"].endswith("sim_pinhole.toml")
    ortho = report["also"]["orthographic model"]
    assert ortho["calib"].endswith("sim.toml") and ortho["frames"] == 3
    # the pinhole frames through their own model: good; through the orthographic one: millimetres off
    assert report["tip_error_mm"]["median"] < 0.3
    assert ortho["tip_error_mm"]["median"] > report["tip_error_mm"]["median"]
    main(["eval-vision", "--frames", "2", "--seed", "2"])
    text = capsys.readouterr().out
    assert "colour, pinhole model" in text and "colour, orthographic" in text


def test_eval_vision_refuses_zero_frames(capsys):
    assert main(["eval-vision", "--frames", "0"]) == 2
    assert "--frames must be positive" in capsys.readouterr().err


def test_a_long_failure_is_cut_at_a_word_and_marked() -> None:
    from evaluation.vision_eval import failure_kind

    long = (
        "frame 3: F6 tip not found in enough views: the vice thumb's marker was hidden behind the bottle "
        "in every mirror view that sees it (2 of 7 views)"
    )
    kind = failure_kind(long)
    assert len(kind) <= 70 and kind.endswith(" …"), kind
    assert long.split(":", 1)[1].strip().startswith(kind[:-2]), "whole words, from the start of the reason"
    assert failure_kind("frame 9: F1 tip not found (0 views)") == "F1 tip not found"
    assert failure_kind("") == "unknown"


@pytest.mark.timeout(120)
def test_eval_vision_through_a_tank_wall_reconstructs_with_the_calibration_fitted_through_it(
    capsys, tmp_path, monkeypatch
):
    monkeypatch.setenv("SOFTHAND_CACHE", str(tmp_path))
    assert main(["eval-vision", "--frames", "4", "--seed", "2", "--refraction", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["refraction"] is True and report["wall"]["index"] == pytest.approx(1.333)
    assert max(v["rms"] for v in report["wall"]["reprojection_px"].values()) < 0.3
    ignored = report["also"]["pinhole model, the wall ignored"]
    assert "fitted through it" in report["calib"] and ignored["calib"].endswith("sim_pinhole.toml")
    assert "orthographic model" not in report["also"]
    # calibrated through the wall: a pinhole model takes it up; the wall ignored: millimetres off
    assert report["tip_error_mm"]["median"] < 0.3 < ignored["tip_error_mm"]["median"]
    assert main(["eval-vision", "--frames", "2", "--refraction", "--camera", "ortho"]) == 2
    assert "needs a pinhole calibration" in capsys.readouterr().err
