"""``softhand eval-vision --detector learned``: same report keys as the colour detector, same frames, IoU."""

from __future__ import annotations

import argparse

import pytest

from evaluation.vision_eval import evaluate
from softhand.commands.vision import _eval

pytestmark = pytest.mark.timeout(120)


def test_learned_report_has_the_colour_reports_keys_and_the_iou() -> None:
    colour = evaluate(2, seed=3, hard=True, detector="colour")
    learned = evaluate(2, seed=3, hard=True, detector="learned")
    assert set(learned) == set(colour)
    assert learned["detector"] == "learned" and colour["detector"] == "colour"
    assert learned["occlusion"] and learned["hard"]
    assert colour["segmentation_iou"] is None
    iou = learned["segmentation_iou"]
    assert set(iou) == {"F1", "F2", "F3", "F4", "F5", "F6", "mean"}
    assert all(v is None or 0.0 <= v <= 1.0 for v in iou.values())
    assert iou["mean"] > 0.5


def test_side_by_side_printout(capsys: pytest.CaptureFixture[str]) -> None:
    args = argparse.Namespace(
        frames=2,
        seed=4,
        occlusion=False,
        noise=False,
        calib=None,
        camera="ortho",
        detector="learned",
        hard=True,
        refraction=False,
        json=False,
    )
    assert _eval(args) == 0
    out = capsys.readouterr().out
    assert "colour" in out and "learned" in out and "(hard)" in out
    assert "reconstruction rate" in out and "finger-mask IoU" in out
