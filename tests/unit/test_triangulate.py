"""Reconstruction through the pinhole model without images: true 3D tips projected through the simulated rig's
pinhole views (examples/calib/sim_pinhole.toml), then triangulated, matched to fingers and refined; image
directions of a known 3D direction combined back into it; and a rendered round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinematics.model import HandModel
from kinematics.names import FINGERS
from kinematics.workspace import WorkspaceDatabase
from sim.render import Renderer
from vision.boundary import combine_directions, image_frame, line_in_yz
from vision.calib import load_calib, sim_calib
from vision.detect import Detections, TipDetection, ViewDetections
from vision.reconstruct import Reconstructor
from vision.transmit import TipPrior, Transmitter
from vision.transmit_rays import OrthoTransmitter, RayTransmitter, transmitter_for
from vision.triangulate import ray_midpoints, refine_points

ROOT = Path(__file__).resolve().parents[2]
PINHOLE = ROOT / "examples" / "calib" / "sim_pinhole.toml"


@pytest.fixture(scope="module")
def rig():
    model = HandModel()
    return load_calib(PINHOLE), model, TipPrior(model)


def _detections(calib, tips: np.ndarray, rng=None, noise_px: float = 0.0, shuffle: bool = True) -> Detections:
    """Every tip (6, 3) mm projected into every view it lands in, optionally with pixel noise, in a shuffled
    order per view (a detector knows no labels)."""
    rng = rng or np.random.default_rng(0)
    views = {}
    for name, view in calib.views.items():
        uv = view.project(tips) + rng.normal(0.0, noise_px, (len(tips), 2))
        w, h = view.size
        inside = [p for p in uv if 0 <= p[0] < w and 0 <= p[1] < h]
        if shuffle:
            rng.shuffle(inside)
        views[name] = ViewDetections(name, [TipDetection(np.asarray(p), 1.0, 200.0) for p in inside])
    return Detections(views)


def test_rays_of_projected_points_meet_at_them(rig):
    calib, _, _ = rig
    rng = np.random.default_rng(1)
    points = rng.uniform([-50, -50, 20], [50, 50, 110], (40, 3))
    names = ["front", "left", "top"]
    origins, dirs = [], []
    for name in names:
        o, d = calib.views[name].rays(calib.views[name].project(points))
        origins.append(o)
        dirs.append(d)
    o, d = np.stack(origins, axis=1), np.stack(dirs, axis=1)
    got, ok = ray_midpoints(o, d, np.ones((40, 3), bool))
    assert ok.all()
    assert np.abs(got - points).max() < 1e-6
    # one ray alone, or two parallel ones, determine nothing
    mask = np.zeros((40, 3), bool)
    mask[:, 0] = True
    assert not ray_midpoints(o, d, mask)[1].any()


def test_refinement_minimises_the_reprojection_error(rig):
    calib, _, _ = rig
    rng = np.random.default_rng(2)
    points = rng.uniform([-40, -40, 30], [40, 40, 100], (6, 3))
    views = [calib.views[n] for n in ("front", "left", "top", "right")]
    obs = [[(v, v.project(p) + rng.normal(0, 0.5, 2)) for v in views] for p in points]
    start = points + rng.normal(0, 1.5, points.shape)
    got, err = refine_points(start, obs)

    def sq(p, o):
        return sum(float(np.sum((v.project(p) - uv) ** 2)) for v, uv in o)

    for p, g, s, o in zip(points, got, start, obs, strict=True):
        assert sq(g, o) < sq(s, o)
        assert sq(g, o) <= sq(p, o) + 1e-9  # no worse than the truth: the least squares
        assert np.linalg.norm(g - p) < 0.5
    for g, o, e in zip(got, obs, err, strict=True):  # the remaining error per observation, px
        assert e == pytest.approx([np.linalg.norm(v.project(g) - uv) for v, uv in o], abs=1e-9)


def test_the_rows_project_as_opencv_to_the_bit(rig):
    """The refinement's compiled projection (vision.refit_kernels) is cv2.projectPoints written out: the
    same pixels and Jacobian, bit for bit, in every pinhole view; the orthographic views' as theirs."""
    import cv2

    from vision.triangulate import _Rows

    calib, _, _ = rig
    rng = np.random.default_rng(5)
    points = rng.uniform([-40, -40, 30], [40, 40, 100], (50, 3))
    ortho = load_calib(ROOT / "examples" / "calib" / "sim.toml")
    for views in (list(calib.views.values()), list(ortho.views.values())):
        rows = _Rows([[(v, np.zeros(2)) for v in views] for _ in points])
        uv, d = rows.project(points)
        for j, v in enumerate(views):
            at = np.flatnonzero(rows.view == j)
            if v.model == "pinhole":
                k, dist = v.intrinsics
                rvec = np.asarray(v.rvec, float)
                ref, jac = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, v.translation, k, dist)
                ref_d = jac[:, 3:6].reshape(-1, 2, 3) @ v.rotation
            else:
                ref = v.project(points)
                ref_d = np.broadcast_to(np.stack([v.u_vec, v.v_vec]) / v.mm_per_px, (len(points), 2, 3))
            assert np.array_equal(uv[at], ref.reshape(-1, 2))
            assert np.array_equal(d[at], ref_d)


def test_the_pinhole_calibration_triangulates_and_the_orthographic_one_reads_axes(rig):
    calib, _, prior = rig
    assert isinstance(transmitter_for(calib, prior), RayTransmitter)
    # the paper's axis reading, its tips then refined and refitted (not the rays' candidates)
    ortho = transmitter_for(sim_calib(), prior)
    assert isinstance(ortho, OrthoTransmitter) and isinstance(ortho, Transmitter)
    assert not isinstance(ortho, RayTransmitter)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_projected_tips_come_back_labelled_and_exact(rig, seed):
    calib, model, prior = rig
    rng = np.random.default_rng(seed)
    cfg = model.random_config(rng)
    tips = model.forward(cfg).tips
    got = RayTransmitter(calib, prior).transmit(_detections(calib, tips, rng))
    assert sorted(got) == sorted(FINGERS)
    for i, f in enumerate(FINGERS):
        assert np.linalg.norm(got[f].position - tips[i]) < 1e-3, f
        assert got[f].disagreement_mm < 1e-3
        assert len(got[f].views) >= 2


def test_noisy_tips_are_refined_within_a_tenth_of_a_millimetre(rig):
    calib, model, prior = rig
    rng = np.random.default_rng(8)
    errs = []
    for _ in range(6):
        tips = model.forward(model.random_config(rng)).tips
        got = RayTransmitter(calib, prior).transmit(_detections(calib, tips, rng, noise_px=0.2))
        errs += [np.linalg.norm(got[f].position - tips[i]) for i, f in enumerate(FINGERS) if f in got]
    assert len(errs) >= 34
    assert np.median(errs) < 0.1


def test_the_orthographic_reading_misplaces_pinhole_tips(rig):
    """The reason for the model: through the orthographic calibration the same pixels put fingertips
    millimetres off; through the pinhole model they are exact."""
    calib, model, prior = rig
    ortho = sim_calib()
    rng = np.random.default_rng(11)
    tips = model.forward(model.random_config(rng)).tips
    det = _detections(calib, tips, rng, shuffle=False)
    exact = RayTransmitter(calib, prior).transmit(det)
    off = Transmitter(ortho, prior).transmit(det)
    err_ortho = [np.linalg.norm(off[f].position - tips[i]) for i, f in enumerate(FINGERS) if f in off]
    err_pin = [np.linalg.norm(exact[f].position - tips[i]) for i, f in enumerate(FINGERS)]
    assert max(err_pin) < 1e-3
    assert np.median(err_ortho) > 0.5


def test_image_directions_through_the_pinhole_model_give_the_3d_direction(rig):
    calib, _, _ = rig
    tip = np.array([25.0, -10.0, 85.0])
    d = np.array([0.3, -0.2, 0.93])
    d /= np.linalg.norm(d)
    items = []
    for name in ("front", "left", "top"):
        v = calib.views[name]
        a, b = v.project(np.stack([tip, tip + 5.0 * d]))
        frame, d2 = image_frame(v, a, (b - a) / np.linalg.norm(b - a))
        items.append((frame, d2, 1.0))
    got, cond = combine_directions(items)
    assert got == pytest.approx(d, abs=1e-4)
    assert cond > 0.1
    # read through the views' axes at their centres (as the orthographic model would), it is off by degrees
    flat = []
    for name in ("front", "left", "top"):
        v = calib.views[name]
        a, b = v.project(np.stack([tip, tip + 5.0 * d]))
        flat.append((v, (b - a) / np.linalg.norm(b - a), 1.0))
    naive, _ = combine_directions(flat)
    assert np.degrees(np.arccos(np.clip(naive @ d, -1, 1))) > 0.5


def test_a_line_in_a_side_view_is_read_in_the_thumbs_plane(rig):
    calib, _, _ = rig
    tip = np.array([30.0, 20.0, 70.0])
    line = np.array([0.0, 0.6, -0.8])  # in the plane x = 30
    for name in ("left", "right"):
        v = calib.views[name]
        a, b = v.project(np.stack([tip, tip + 10.0 * line]))
        e = line_in_yz(v, a, b - a)
        assert abs(abs(float(e @ line)) / np.linalg.norm(e) - 1.0) < 1e-6


def test_a_rendered_pinhole_round_trip(rig):
    """The ray-cast camera draws each ball with the outline its tangent cone cuts out through the pinhole
    model (an ellipse off the axis, its size from its depth), caps where the finger covers it: the
    pipeline, its balls fitted again with the outline the model projects at each triangulated tip, gets
    the poses back through the same model."""
    calib, model, _ = rig
    recon = Reconstructor(calib, model, WorkspaceDatabase.build(model))
    renderer = Renderer(calib, model, seed=7)
    rng = np.random.default_rng(21)
    theta_err, tip_err, ok = [], [], 0
    for k in range(8):
        cfg = model.random_config(rng)
        truth = renderer.render(cfg, frame_index=k)
        out = recon.reconstruct(truth.image, k)
        ok += out.ok
        for i, f in enumerate(FINGERS):
            fr = out.fingers[f]
            if fr.ok:
                theta_err.append(abs(np.degrees(fr.theta - cfg.theta[i])))
                tip_err.append(np.linalg.norm(fr.tip_mm - truth.pose.tips[i]))
    assert ok >= 7
    assert np.median(theta_err) < 0.5
    assert np.median(tip_err) < 0.2


def test_the_seed_rows_are_each_views_projection_and_scale(rig):
    """vision.refit_kernels.seed_rows_kernel (the ball refit's predictions) against each view's
    ``project`` and ``mm_per_px_at``: the pixels to the bit (NaN behind a pinhole camera), the scales to
    rounding, in either camera model."""
    from vision.refit_kernels import seed_rows_kernel
    from vision.triangulate import view_tables

    calib, _, _ = rig
    rng = np.random.default_rng(11)
    points = rng.uniform([-60, -60, -150], [60, 60, 150], (400, 3))  # some behind a view
    ortho = load_calib(ROOT / "examples" / "calib" / "sim.toml")
    for views in (tuple(calib.views.values()), tuple(ortho.views.values())):
        row_view = rng.integers(0, len(views), len(points))
        uv, scale = np.empty((len(points), 2)), np.empty(len(points))
        seed_rows_kernel(points, row_view, *view_tables(views), uv, scale)
        for j, v in enumerate(views):
            at = row_view == j
            np.testing.assert_array_equal(uv[at], v.project(points[at]))
            np.testing.assert_allclose(scale[at], v.mm_per_px_at(points[at]), rtol=1e-14)


def _one_view_only(calib, model, finger: str):
    """A rendered frame's truth and its detections with ``finger``'s dropped from every view but the one
    that shows its ball best (the masks keep the ball: the detector's fits failed there)."""
    from sim.render import Realism
    from vision.detect import ColourDetector

    truth = Renderer(calib, model, Realism.none(), seed=3).render(
        model.random_config(np.random.default_rng(5))
    )
    det = ColourDetector().detect(truth.image, calib)
    i = FINGERS.index(finger)
    share = {n: float(truth.tips_share[n][i]) for n in calib.views}
    keep = max(share, key=share.get)
    dropped = 0
    for name, vd in det.views.items():
        uv = calib.views[name].from_composite(truth.tips_px[name])[i]
        near = [t for t in vd.tips if np.hypot(*(t.uv - uv)) < 3.0]
        if name != keep:
            vd.tips = [t for t in vd.tips if all(t is not n for n in near)]
            dropped += bool(near)
        else:
            assert near  # the one view's own detection is there
    assert dropped >= 2 and sum(s >= 0.5 for s in share.values()) >= 3
    return truth, det


def test_a_missing_fingers_ball_found_in_one_view_only_is_found_again_in_the_others(rig):
    """A ball whose first fits failed in every view but one (its blob merged with another ball's or an
    object of its colour) has no pair of detections: its tip is looked for along the lone detection's
    ray, fitted again in the views whose ball mask holds it, and found within a few tenths of a mm."""
    calib, model, prior = rig
    truth, det = _one_view_only(calib, model, "F3")
    tx = RayTransmitter(calib, prior)
    tips = tx.transmit(det)
    # the assignment gives the finger the nearest candidate it can reach (a ghost of other balls'
    # detections, near its reach here): without it the finger is missing
    ghost = tips.pop("F3", None)
    assert ghost is None or np.linalg.norm(ghost.position - truth.pose.tips[2]) > 5.0
    found = tx._found_again(tips, det)
    assert "F3" in found and len(found["F3"].views) >= 2
    assert np.linalg.norm(found["F3"].position - truth.pose.tips[2]) < 0.5


def test_a_ghost_of_two_views_gives_way_to_its_ball_seen_in_more_with_the_near_pairs_searched(rig):
    """With ``search_near_pairs`` a tip of two views near its finger's reach (the ghost the assignment
    made) is looked for again and replaced by the ball more views see; without, it stays."""
    calib, model, prior = rig
    truth, det = _one_view_only(calib, model, "F3")
    tx = RayTransmitter(calib, prior)
    tx.search_near_pairs = True
    tip = tx.transmit(det)["F3"]
    assert len(tip.views) >= 3 and np.linalg.norm(tip.position - truth.pose.tips[2]) < 0.5
    truth, det = _one_view_only(calib, model, "F3")
    ghost = RayTransmitter(calib, prior).transmit(det).get("F3")
    assert ghost is None or np.linalg.norm(ghost.position - truth.pose.tips[2]) > 5.0
