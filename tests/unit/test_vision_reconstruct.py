"""Round trips (render a pose, reconstruct it, get it back) and bad frames that fail with a reason."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS
from kinematics.slope import line_angle_diff
from kinematics.workspace import WorkspaceDatabase
from sim.render import Renderer
from vision.boundary import AxisRequest, combine_directions, combine_directions_many, local_axes
from vision.calib import sim_calib
from vision.reconstruct import Reconstructor, _uncrossed
from vision.transmit import Tip3D


@pytest.fixture(scope="module")
def setup():
    calib = sim_calib()
    model = HandModel()
    recon = Reconstructor(calib, model, WorkspaceDatabase.build(model))
    return calib, model, recon, Renderer(calib, model, seed=7)


def test_round_trip_gets_the_pose_back(setup):
    _, model, recon, renderer = setup
    rng = np.random.default_rng(21)
    theta_err, tip_err, ok = [], [], 0
    for k in range(12):
        cfg = model.random_config(rng)
        truth = renderer.render(cfg, frame_index=k)
        out = recon.reconstruct(truth.image, k)
        ok += out.ok
        for i, f in enumerate(FINGERS):
            fr = out.fingers[f]
            if fr.ok:
                theta_err.append(abs(np.degrees(fr.theta - cfg.theta[i])))
                tip_err.append(np.linalg.norm(fr.tip_mm - truth.pose.tips[i]))
        assert set(out.timings_ms) >= {"detect_ms", "transmit_ms", "boundary_ms", "mapping_ms", "total_ms"}
    assert ok >= 10
    assert np.median(theta_err) < 1.5
    assert np.median(tip_err) < 0.3


def test_a_gentle_pose_is_recovered_finger_by_finger(setup):
    _, _, recon, renderer = setup
    cfg = HandConfig.from_degrees(palm=(10, 8, 12), phi=(3, -2, 4, -3, 5, -5), theta=(35, 45, 30, 40, 35, 40))
    out = recon.reconstruct(renderer.render(cfg).image)
    assert out.ok, out.failure
    # long fingers within 2°; the thumbs, whose palm actuator and bending trade off, within 3.5°
    err = np.abs(np.degrees(out.config.theta - cfg.theta))
    assert err[:4].max() < 2.0 and err[4:].max() < 3.5, err
    assert np.degrees(out.config.palm) == pytest.approx(np.degrees(cfg.palm), abs=2.0)
    truth = renderer.model.forward(cfg)
    for i, f in enumerate(FINGERS[4:]):
        fr = out.fingers[f]
        assert fr.slope_rad is not None
        # the skeleton slope is a few degrees off where a long finger crosses the thumb in its view
        assert abs(np.degrees(line_angle_diff(fr.slope_rad, truth.thumb_slopes[i]))) < 6.0
    for f in FINGERS:
        assert out.fingers[f].confidence > 0.2
        assert len(out.fingers[f].views) >= 2


def _truncated(img: np.ndarray) -> np.ndarray:
    """What FFmpeg's MJPEG decoder makes of a JPEG cut short: the missing rows in one flat grey."""
    out = img.copy()
    out[600:] = 128
    return out


def test_bad_frames_fail_with_a_reason_and_the_pipeline_goes_on(setup):
    _calib, _model, recon, renderer = setup
    good = renderer.render(HandConfig.from_degrees(theta=(30,) * 6)).image
    cases = {
        "black": np.zeros_like(good),
        "saturated": np.full_like(good, 255),
        "1280×960": cv2.resize(good, (640, 480)),
        "truncated": _truncated(good),
        "no image": None,
    }
    ok, buf = cv2.imencode(".jpg", good)
    assert ok
    cut = cv2.imdecode(np.frombuffer(buf.tobytes()[:1000], np.uint8), cv2.IMREAD_COLOR)
    if cut is not None:  # libjpeg may or may not decode a stub; either way the frame must fail
        cases["truncated "] = cut
    for word, frame in cases.items():
        out = recon.reconstruct(frame)
        assert not out.ok
        assert word.strip() in out.failure or (word.endswith(" ") and out.failure), (word, out.failure)
        assert all(not fr.ok and fr.reason for fr in out.fingers.values())
        assert np.isnan(out.config.theta).all()
    assert recon.reconstruct(good).ok


def test_a_finger_hidden_everywhere_is_reported_missing(setup):
    calib, _, recon, renderer = setup
    res = renderer.render(HandConfig.from_degrees(theta=(30,) * 6), labels=True)
    img = res.image.copy()
    for name, view in calib.views.items():
        x, y = np.round(res.tips_px[name][2]).astype(int)
        r = int(np.ceil(calib.marker_radius_mm / view.mm_per_px)) + 3
        cv2.circle(img, (x, y), r, (110, 100, 50), -1)  # paint F3's ball over with water
    out = recon.reconstruct(img)
    assert not out.ok
    assert not out.fingers["F3"].ok and "not found" in out.fingers["F3"].reason
    assert "F3" in out.failure
    assert out.fingers["F1"].ok


@pytest.mark.parametrize(
    ("palm", "phi", "theta"),
    [
        ((18.4, 4.9, 0), (-3.2, 2.5, 2.5, 0.7, 4.2, -2.9), (84.1, 88.4, 0, 0, 50.0, 0)),
        ((23.5, 12.9, 0), (-3.4, -0.6, 3.7, 0.6, 4.6, -5.0), (85.6, 91.5, 0, 0, 54.8, 0)),
    ],
)
def test_neighbours_bent_alike_are_not_paired_across(setup, palm, phi, theta):
    """F1 and F2 bent ~90 deg: their balls merge in the front and back views, and F2's ball there paired with
    F1's in the side views made a ghost of three views 5 mm from F1's tip (the paper's reading and the
    two-view recovery alike); the top view, which tells them apart, must win."""
    _, _, recon, renderer = setup
    cfg = HandConfig.from_degrees(palm=palm, phi=phi, theta=theta)
    truth = renderer.render(cfg)
    out = recon.reconstruct(truth.image)
    assert out.ok, out.failure
    for i, f in enumerate(FINGERS[:2]):
        assert np.linalg.norm(out.tips[f].position - truth.pose.tips[i]) < 0.5, f
    err = np.abs(np.degrees(out.config.theta - cfg.theta))
    assert err[:4].max() < 2.0
    # F6 lies straight beside a palm bent 18-23 deg: its θ against P3's angle rests on its direction and
    # slope, with the tip 0.02 mm off (0.1 mm before the refit's narrow inner band) the two settle 1-3.4 deg
    # apart over twelve noise seeds (0.05-2.3 before): a known weakness of straight thumbs, kept in view
    assert err[4:].max() < 4.0


def test_combine_directions_intersects_view_planes():
    calib = sim_calib()
    d = np.array([0.3, -0.2, 0.93])
    d /= np.linalg.norm(d)
    items = []
    for name in ("front", "left", "top"):
        v = calib.views[name]
        d2 = np.array([d @ v.u_vec, d @ v.v_vec])
        items.append((v, d2 / np.linalg.norm(d2), 1.0))
    got, cond = combine_directions(items)
    assert got == pytest.approx(d, abs=1e-9)
    assert cond > 0.1
    # one straying view is outvoted
    bad = [*items, (calib.views["back"], np.array([1.0, 0.0]), 1.0)]
    got, _ = combine_directions(bad)
    assert np.degrees(np.arccos(np.clip(got @ d, -1, 1))) < 1.0


def test_another_mirror_layout_reconstructs_alike():
    import tomllib

    from vision.calib import Calibration, default_calib_path

    data = tomllib.loads(default_calib_path().read_text())
    data["views"]["top"]["flip"] = "vertical"
    data["views"]["front"]["flip"] = "none"
    data["views"]["left"]["mm_per_px"] = 0.55
    data["views"]["left"]["origin_px"] = [190.0, 370.0]
    calib = Calibration.from_dict(data, "other rig")
    model = HandModel()
    recon = Reconstructor(calib, model, WorkspaceDatabase.build(model))
    cfg = HandConfig.from_degrees(palm=(5, 10, 5), theta=(40, 50, 35, 45, 30, 35))
    out = recon.reconstruct(Renderer(calib, model, seed=3).render(cfg).image)
    assert out.ok, out.failure
    assert np.degrees(out.config.theta) == pytest.approx(np.degrees(cfg.theta), abs=2.0)


def test_batched_local_axes_and_directions_equal_one_at_a_time(setup):
    calib, model, recon, renderer = setup
    cfg = model.random_config(np.random.default_rng(5))
    frame = renderer.render(cfg).image
    det = recon.detector.detect(frame, calib)
    tips = recon.transmitter.transmit(det)
    assert len(tips) >= 4
    reqs = [
        r
        for f, tip in tips.items()
        for name in tip.views
        if (r := recon._axis_request(f, tip, det, name)) is not None
    ]
    # one near a view's edge (the annulus leaves the view) and one on water (no body: no axis)
    body = reqs[0].body
    reqs.append(AxisRequest(body, np.array([3.0, 5.0]), reqs[0].start_px, reqs[0].stop_px, 7.0, 0.5, 2.0))
    reqs.append(AxisRequest(np.zeros_like(body), reqs[0].tip_uv, reqs[0].start_px, reqs[0].stop_px, 7.0))
    together = local_axes(reqs)
    assert sum(a is not None for a in together) >= len(tips)
    assert together[-1] is None
    for req, got in zip(reqs, together, strict=True):
        alone = local_axes([req])[0]
        assert (alone is None) == (got is None)
        if got is not None:
            assert got.direction == pytest.approx(alone.direction, abs=1e-12)
            assert (got.exit_angle, got.weight, got.reach_px) == pytest.approx(
                (alone.exit_angle, alone.weight, alone.reach_px), abs=1e-12
            )
    groups = [
        [
            (calib.views[n], a.direction, a.weight)
            for n in tip.views
            if (a := recon._axis(f, tip, det, n)) is not None
        ]
        for f, tip in tips.items()
    ]
    groups += [groups[0][:1], []]  # too few views: no direction
    many = combine_directions_many(groups)
    assert many[-1] is None and many[-2] is None
    for items, got in zip(groups, many, strict=True):
        alone = combine_directions(items)
        assert (alone is None) == (got is None)
        if got is not None:
            assert got[0] == pytest.approx(alone[0], abs=1e-12)
            assert got[1] == pytest.approx(alone[1], abs=1e-12)


def test_the_joint_prior_trees_answer_as_each_fingers_own(setup):
    _, model, recon, _ = setup
    prior = recon.prior
    rng = np.random.default_rng(8)
    pts = model.forward(model.random_config(rng)).tips + rng.normal(0, 3.0, (6, 3))
    pts = np.vstack([pts, pts + 40.0])  # some far from every workspace
    each = np.stack([prior.distance(f, pts) for f in FINGERS])
    np.testing.assert_allclose(prior.distances(pts), each, rtol=0, atol=1e-9)
    bounded = prior.distances(pts, max_mm=3.5)
    near = each < 3.5
    np.testing.assert_allclose(bounded[near], each[near], rtol=0, atol=1e-9)
    assert np.isinf(bounded[~near]).all()
    dirs = rng.normal(size=(len(pts), 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    fingers = [FINGERS[k % 6] for k in range(len(pts))]
    np.testing.assert_allclose(
        prior.finger_distances(fingers, pts), [each[k % 6, k] for k in range(len(pts))], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(
        prior.pose_distances(fingers, pts, dirs),
        [prior.pose_distance(f, p, d) for f, p, d in zip(fingers, pts, dirs, strict=True)],
        rtol=0,
        atol=1e-9,
    )


def test_crossed_labels_of_two_neighbours_are_put_back(setup):
    """F2 and F3 bent 73° and 96° on a palm bent 22°: with their observations exchanged each tip is still
    near a place its new finger can reach alone, but not both on the palm actuator they share, and the
    mapping fails; the reconstruction maps the hand again with them exchanged back and explains all six."""
    from kinematics.mapping import FingerObservation

    _, model, recon, _ = setup
    cfg = HandConfig.from_degrees(palm=(24.2, 22.2, -8.9), theta=(-58.3, 73.2, 96.1, -16.3, 61.2, 36.6))
    pose = model.forward(cfg)
    obs = {
        f: FingerObservation(pose.tips[i], pose.tip_rotations[i][:, 2], None) for i, f in enumerate(FINGERS)
    }
    crossed = {**obs, "F2": obs["F3"], "F3": obs["F2"]}
    fit = recon.mapper.map_hand(crossed)
    assert not fit.ok
    tips = {f: Tip3D(f, o.tip_mm, {}, 0.0, np.zeros(3)) for f, o in crossed.items()}
    extras = {f: (o.direction, None) for f, o in crossed.items()}
    fixed, tips2, _ = _uncrossed(recon.mapper, fit, crossed, tips, extras)
    assert fixed.ok
    assert np.allclose(tips2["F2"].position, pose.tips[1]) and np.allclose(tips2["F3"].position, pose.tips[2])
    assert np.degrees(np.abs(fixed.config.theta - cfg.theta)).max() < 0.5
