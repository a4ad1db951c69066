"""The shipped ONNX models through onnxruntime on rendered frames: what they find, against the truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from evaluation.conditions import HARD_REALISM
from evaluation.truth import seen_labels
from kinematics import FINGERS, HandModel
from sim.render import LABEL_FINGER, LABEL_MARKER, Bottle, Realism, Renderer
from vision.calib import Calibration, sim_calib
from vision.detect import ColourDetector, Detector
from vision.errors import VisionError
from vision.learned.detector import (
    BOUNDARY_MODEL,
    TIPS_MODEL,
    LearnedDetector,
    LearnedViewDetections,
    ball_disks,
)
from vision.reconstruct import Reconstructor
from vision.store import load_workspace

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def calib() -> Calibration:
    return sim_calib()


@pytest.fixture(scope="module")
def detector() -> LearnedDetector:
    return LearnedDetector(finger_labels=True)


def _frames(calib: Calibration, realism: Realism, n: int, seed: int, bottle: bool):
    model = HandModel()
    renderer = Renderer(calib, model, realism, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        b = Bottle.random(rng) if bottle else None
        out.append(renderer.render(model.random_config(rng), bottle=b, labels=True))
    return renderer, out


def _tip_scores(calib, detector, renderer, frames, tol_px: float):
    found = total = false = 0
    errs = []
    for truth in frames:
        det = detector.detect(truth.image, calib)
        _, visible = seen_labels(renderer, truth)
        for name, view in calib.views.items():
            uv_true = view.from_composite(truth.tips_px[name])
            tips = det.views[name].tips
            got = np.array([t.uv for t in tips]) if tips else np.zeros((0, 2))
            used = np.zeros(len(got), bool)
            for i in np.flatnonzero(visible[name]):
                total += 1
                if len(got):
                    d = np.hypot(*(got - uv_true[i]).T)
                    j = int(np.argmin(d))
                    if d[j] < tol_px:
                        found += 1
                        used[j] = True
                        errs.append(float(d[j]))
            # false: a detection at no ball. One at a ball that shows less than half its disc (a cap, its
            # own finger or a neighbour in front: the ray-cast camera draws them) found a real tip; recall
            # does not ask for those, and they are not false either
            for j in np.flatnonzero(~used):
                false += int(np.hypot(*(uv_true - got[j]).T).min() >= tol_px)
    return found / total, false / (len(frames) * len(calib.views)), float(np.median(errs))


def test_shipped_models_are_in_the_package() -> None:
    for p in (TIPS_MODEL, BOUNDARY_MODEL):
        assert p.is_file() and p.stat().st_size > 10_000
        assert p.with_suffix(".md").is_file()  # its model card


def test_learned_detector_is_a_detector(detector: LearnedDetector) -> None:
    assert isinstance(detector, Detector)
    assert detector.size % 4 == 0


def test_tips_found_on_clean_frames(calib: Calibration, detector: LearnedDetector) -> None:
    renderer, frames = _frames(calib, Realism(), 3, seed=101, bottle=False)
    recall, false, median_px = _tip_scores(calib, detector, renderer, frames, tol_px=4.0)
    assert recall >= 0.9
    assert false <= 0.5
    assert median_px < 1.0  # sub-pixel after the ball-mask refinement (a pixel is ~0.45 mm)


def test_tips_found_under_hard_conditions(calib: Calibration, detector: LearnedDetector) -> None:
    renderer, frames = _frames(calib, HARD_REALISM, 3, seed=202, bottle=True)
    recall, false, median_px = _tip_scores(calib, detector, renderer, frames, tol_px=4.0)
    assert recall >= 0.8
    assert false <= 1.0
    assert median_px < 1.5


def test_finger_masks_match_the_truth(calib: Calibration, detector: LearnedDetector) -> None:
    renderer, frames = _frames(calib, HARD_REALISM, 2, seed=303, bottle=True)
    inter = np.zeros(6)
    union = np.zeros(6)
    body_i = body_u = 0
    for truth in frames:
        det = detector.detect(truth.image, calib)
        labels, _ = seen_labels(renderer, truth)
        for name in calib.views:
            vd = det.views[name]
            assert isinstance(vd, LearnedViewDetections)
            assert vd.body is not None and vd.body.shape == labels[name].shape
            lab = labels[name]
            t_body = (lab >= LABEL_FINGER) & (lab < LABEL_FINGER + 6)  # the bodies, balls excluded
            body_i += np.count_nonzero(t_body & vd.body)
            body_u += np.count_nonzero(t_body | vd.body)
            for i, f in enumerate(FINGERS):
                t = (labels[name] == LABEL_FINGER + i) | (labels[name] == LABEL_MARKER + i)
                p = vd.finger_mask(f)
                inter[i] += np.count_nonzero(t & p)
                union[i] += np.count_nonzero(t | p)
    assert body_i / body_u > 0.8  # the body mask the side boundaries are traced on
    iou = inter / np.maximum(union, 1)
    assert iou.min() > 0.6, iou


def test_snapped_thumb_sides_move_toward_the_truth(calib: Calibration, detector: LearnedDetector) -> None:
    # the pixels the snapping changes, on clean frames: most of them now agree with the drawn fingers
    unsnapped = LearnedDetector(snap_px=0)
    _, frames = _frames(calib, Realism(), 3, seed=5, bottle=False)
    changed = agree = 0
    for truth in frames:
        snapped_det, model_det = detector.detect(truth.image, calib), unsnapped.detect(truth.image, calib)
        for name in calib.views:
            lab = truth.labels[name]
            t_body = (lab >= LABEL_FINGER) & (lab < LABEL_FINGER + 6)
            snapped, model = snapped_det.views[name].body, model_det.views[name].body
            moved = snapped != model
            changed += np.count_nonzero(moved)
            agree += np.count_nonzero((snapped == t_body) & moved)
    assert changed > 300  # the sides did move
    assert agree > 0.75 * changed


def test_reconstruction_with_the_learned_detector(calib: Calibration, detector: LearnedDetector) -> None:
    model = HandModel()
    database, _, _ = load_workspace(model)
    recon = Reconstructor(calib, model, database, detector=detector)
    _, frames = _frames(calib, HARD_REALISM, 4, seed=404, bottle=True)
    ok = 0
    errs = []
    for truth in frames:
        res = recon.reconstruct(truth.image)
        ok += int(res.ok)
        for i, f in enumerate(FINGERS):
            if res.fingers[f].ok:
                errs.append(abs(math.degrees(res.fingers[f].theta - truth.config.theta[i])))
        assert "tips_model_ms" in res.detections.timings_ms
    assert ok >= 3
    assert np.median(errs) < 2.0


def _calib_with(calib_dict_extra: dict, tmp_path: Path) -> Calibration:
    import tomllib

    from vision.calib import default_calib_path

    data = tomllib.loads(default_calib_path().read_text())
    data.update(calib_dict_extra)
    return Calibration.from_dict(data, str(tmp_path / "calib.toml"))


def test_the_calibration_chooses_the_detector(tmp_path: Path) -> None:
    from vision.learned.select import detector_from_calib

    assert isinstance(detector_from_calib(sim_calib()), ColourDetector)
    assert isinstance(
        detector_from_calib(_calib_with({"detector": {"kind": "colour"}}, tmp_path)), ColourDetector
    )
    learned = detector_from_calib(
        _calib_with(
            {"detector": {"kind": "learned", "tips_model": str(TIPS_MODEL), "threshold": 0.4}}, tmp_path
        )
    )
    assert isinstance(learned, LearnedDetector) and learned.threshold == 0.4
    with pytest.raises(
        VisionError, match=r"calib.toml: \[detector\]: kind = 'cnn' must be one of colour, learned"
    ):
        detector_from_calib(_calib_with({"detector": {"kind": "cnn"}}, tmp_path))
    with pytest.raises(VisionError, match=r"\[detector\]: threshold must be a number between 0 and 1"):
        detector_from_calib(_calib_with({"detector": {"kind": "learned", "threshold": 3}}, tmp_path))
    with pytest.raises(VisionError, match=r"unknown key\(s\) model"):
        detector_from_calib(_calib_with({"detector": {"kind": "learned", "model": "x.onnx"}}, tmp_path))
    with pytest.raises(VisionError, match=r"missing.onnx: ONNX model not found"):
        detector_from_calib(
            _calib_with({"detector": {"kind": "learned", "tips_model": "missing.onnx"}}, tmp_path)
        )


def test_the_reconstructor_runs_the_detector_its_calibration_names(tmp_path: Path) -> None:
    model = HandModel()
    database, _, _ = load_workspace(model)
    calib = _calib_with({"detector": {"kind": "learned"}}, tmp_path)
    recon = Reconstructor(calib, model, database)
    assert isinstance(recon.detector, LearnedDetector)
    assert isinstance(Reconstructor(sim_calib(), model, database).detector, ColourDetector)


def test_fitted_balls_are_cut_out_of_the_body_as_disks() -> None:
    import cv2

    from vision.detect import TipDetection

    blob = np.zeros((100, 120), np.uint8)
    cv2.circle(blob, (50, 50), 20, 1, -1)  # the model's ball: a few pixels too big
    cv2.circle(blob, (100, 20), 8, 1, -1)  # a ball with no fitted tip stays as the model saw it
    fitted = [
        TipDetection(np.array([50.25, 49.5]), 0.8, np.pi * 15.0**2),
        TipDetection(np.array([100.0, 20.0]), 0.0, np.pi * 15.0**2),
    ]
    out = ball_disks(blob, fitted)
    yy, xx = np.mgrid[0:100, 0:120]
    d = np.hypot(xx - 50.25, yy - 49.5)
    assert out[d < 14.0].all() and not out[(d > 16.0) & (d < 30.0)].any()
    assert out[20, 100] == 1 and out[20, 106] == 1
    assert blob[50, 68] == 1  # the input is left alone


def test_each_fitted_ball_is_drawn_with_its_own_radius() -> None:
    # in a pinhole view a ball's radius changes with its depth: each disk has the radius its tip was
    # fitted with (its area), not the view's
    from vision.detect import TipDetection

    blob = np.zeros((100, 160), np.uint8)
    fitted = [
        TipDetection(np.array([40.0, 50.0]), 0.9, np.pi * 12.0**2),
        TipDetection(np.array([110.0, 50.0]), 0.9, np.pi * 20.0**2),
    ]
    out = ball_disks(blob, fitted)
    yy, xx = np.mgrid[0:100, 0:160]
    for (cx, cy), r in (((40.0, 50.0), 12.0), ((110.0, 50.0), 20.0)):
        d = np.hypot(xx - cx, yy - cy)
        assert out[d < r - 1.0].all() and not out[(d > r + 1.0) & (d < r + 3.0)].any()


def test_a_ball_overlapping_a_found_one_is_found_from_the_mask() -> None:
    import cv2

    r = 16.0
    ball = np.zeros((120, 140), np.uint8)
    cv2.circle(ball, (50, 60), round(r), 1, -1)
    cv2.circle(ball, (62, 66), round(r), 1, -1)  # 13.4 px away: one heatmap peak for both
    cv2.circle(ball, (120, 20), 3, 1, -1)  # a speck: not a ball
    coarse = cv2.resize(ball, (35, 30), interpolation=cv2.INTER_AREA) >= 0.5  # the model's cells: 4 px
    peak = np.array([[50.0, 60.0]])
    seeds = LearnedDetector._missed_balls(coarse[None], [ball], [peak], [(140, 120)], np.array([r]))
    assert len(seeds) == 1 and len(seeds[0]) == 1
    assert np.hypot(*(seeds[0][0] - (62.0, 66.0))) < 1.5
    both = np.array([[50.0, 60.0], [62.0, 66.0]])
    again = LearnedDetector._missed_balls(coarse[None], [ball], [both], [(140, 120)], np.array([r]))
    assert len(again[0]) == 0


def test_balls_overlapping_by_more_than_half_a_radius_are_seeded_from_the_blob() -> None:
    import cv2

    r = 16.0
    ball = np.zeros((120, 140), np.uint8)
    cv2.circle(ball, (50, 60), round(r), 1, -1)
    cv2.circle(ball, (60, 68), round(r), 1, -1)  # 12.8 px away: one blob of 1.5 balls' area, one peak
    coarse = cv2.resize(ball, (35, 30), interpolation=cv2.INTER_AREA) >= 0.5
    peak = np.array([[50.0, 60.0]])
    seeds = LearnedDetector._merged_balls(coarse, ball, r, [peak, np.zeros((0, 2))])
    assert len(seeds) >= 1
    assert np.hypot(*(seeds - (60.0, 68.0)).T).min() < 3.0  # a seed the fit starts from, near the ball
    assert np.hypot(*(seeds - (50.0, 60.0)).T).min() >= 8.0  # and none on the ball already found
    # a blob with a seed for each of its balls needs none
    both = np.array([[50.0, 60.0], [60.0, 68.0]])
    assert len(LearnedDetector._merged_balls(coarse, ball, r, [both])) == 0
    # nor does a single ball
    one = np.zeros_like(ball)
    cv2.circle(one, (50, 60), round(r), 1, -1)
    c1 = cv2.resize(one, (35, 30), interpolation=cv2.INTER_AREA) >= 0.5
    assert len(LearnedDetector._merged_balls(c1, one, r, [np.zeros((0, 2))])) == 0
