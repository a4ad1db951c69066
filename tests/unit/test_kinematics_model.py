"""The hand model: geometry overrides, forward kinematics, slopes."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics import FINGERS, HandConfig, HandGeometry, HandModel, KinematicsError
from kinematics.pcc import segment_transform
from kinematics.slope import line_angle, line_angle_diff, wrap_line_angle


@pytest.fixture(scope="module")
def model() -> HandModel:
    return HandModel()


def test_straight_hand_points_along_z(model):
    pose = model.forward(HandConfig.zeros())
    np.testing.assert_allclose(pose.tip_directions[:4], np.tile([0, 0, 1.0], (4, 1)), atol=1e-12)
    # Long fingers stand on the arch (35 mm of palm below it, 60 mm of arch), their own length above.
    for i, f in enumerate(FINGERS[:4]):
        g = model.geometry.finger(f)
        assert pose.tips[i, 2] == pytest.approx(35.0 + 60.0 + g.length_mm)
        assert pose.tips[i, 1] == pytest.approx(g.mount.origin_mm[1])


def test_positive_bending_goes_to_the_grasp_side(model):
    out = model.forward(HandConfig.from_degrees(theta=(60, 60, 60, 60, 0, 0)))
    inward = model.forward(HandConfig.zeros())
    assert np.all(out.tips[:4, 0] > inward.tips[:4, 0] + 20)
    back = model.forward(HandConfig.from_degrees(theta=(-60, -60, -60, -60, 0, 0)))
    assert np.all(back.tips[:4, 0] < inward.tips[:4, 0] - 20)


def test_thumbs_bend_across_the_palm(model):
    straight = model.forward(HandConfig.zeros())
    bent = model.forward(HandConfig.from_degrees(theta=(0, 0, 0, 0, 80, 80)))
    assert bent.tips[4, 1] < straight.tips[4, 1] - 20  # main thumb, on the index side, moves toward -y
    assert bent.tips[5, 1] > straight.tips[5, 1] + 20  # vice thumb mirrors it


def test_forward_equals_the_chain_of_transforms(model):
    cfg = HandConfig.from_degrees((10, 20, -5), (3, -4, 5, -6, 7, -8), (30, 60, 90, -40, 50, 20))
    pose = model.forward(cfg)
    g = model.geometry
    for i, f in enumerate(g.fingers):
        palm = g.palm_of(f.name)
        j = model.palm_index[i]
        chain = (
            palm.mount.matrix()
            @ segment_transform(cfg.palm[j], 0.0, palm.length_mm)
            @ f.mount.matrix()
            @ segment_transform(cfg.theta[i], cfg.phi[i], f.length_mm)
        )
        np.testing.assert_allclose(pose.tips[i], chain[:3, 3], atol=1e-9)
        np.testing.assert_allclose(pose.tip_rotations[i], chain[:3, :3], atol=1e-12)
        np.testing.assert_allclose(pose.centrelines[i, -1], chain[:3, 3], atol=1e-9)
        tips, dirs = model.finger_tips(f.name, cfg.finger_params(i, j))
        np.testing.assert_allclose(tips[0], chain[:3, 3], atol=1e-9)
        np.testing.assert_allclose(dirs[0], chain[:3, 2], atol=1e-12)


def test_palm_arch_moves_the_long_fingers_only(model):
    base = model.forward(HandConfig.zeros())
    arched = model.forward(HandConfig.from_degrees(palm=(0, 20, 0)))
    assert np.all(np.abs(arched.tips[:4] - base.tips[:4]).max(axis=1) > 10)
    np.testing.assert_allclose(arched.tips[4:], base.tips[4:])


def test_thumb_slope_matches_a_line_fit(model):
    cfg = HandConfig.from_degrees((20, 0, -10), theta=(0, 0, 0, 0, 70, 40))
    pose = model.forward(cfg)
    for k, i in enumerate((4, 5)):
        pts = model.finger_centrelines(i, cfg.finger_params(i, model.palm_index[i]))[0][:, 1:3]
        # Principal axis by SVD, an independent route to the same total-least-squares line.
        _, _, vt = np.linalg.svd(pts - pts.mean(axis=0))
        expected = wrap_line_angle(np.arctan2(vt[0, 1], vt[0, 0]))
        assert abs(line_angle_diff(pose.thumb_slopes[k], expected)) < 1e-9


def test_line_angles_wrap():
    assert line_angle([[0, 0], [1, 1]]) == pytest.approx(np.pi / 4)
    assert line_angle([[0, 0], [0, 1]]) == pytest.approx(np.pi / 2)
    assert line_angle([[0, 0], [-1, 1]]) == pytest.approx(-np.pi / 4)
    assert line_angle_diff(np.radians(89), np.radians(-89)) == pytest.approx(np.radians(-2))


def test_random_configs_stay_in_range(model):
    rng = np.random.default_rng(0)
    for _ in range(50):
        c = model.random_config(rng, margin=0.1)
        for i, f in enumerate(model.geometry.fingers):
            lo, hi = np.radians(f.theta_range_deg)
            assert lo < c.theta[i] < hi


def test_geometry_override_and_fingerprint():
    g = HandGeometry.from_dict({"fingers": {"F2": {"length_mm": 90, "mount": {"origin_mm": [-12, 9, 0]}}}})
    assert g.finger("F2").length_mm == 90.0
    assert g.fingerprint() != HandGeometry().fingerprint()
    assert HandGeometry.from_dict(g.to_dict()).fingerprint() == g.fingerprint()
    assert HandModel(g).forward(HandConfig.zeros()).tips[1, 2] == pytest.approx(35 + 60 + 90)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"fingers": {"F7": {}}}, r"\[fingers.F7\] is not a finger"),
        ({"fingers": {"F1": {"length": 3}}}, "unknown key 'length'"),
        ({"fingers": {"F1": {"length_mm": -3}}}, "length_mm must be positive"),
        ({"fingers": {"F1": {"theta_range_deg": [90, 10]}}}, "out of order"),
        ({"fingers": {"F1": {"theta_range_deg": [10]}}}, "list of 2 numbers"),
        ({"fingers": {"F1": {"length_mm": "long"}}}, "finite number"),
        ({"palm": {"P2": {"mount": {"axis": [1, 0, 0], "bend_toward": [1, 0, 0]}}}}, "parallel"),
        ({"palm": {"P1": {"range_deg": [40, -10]}}}, "out of order"),
        ({"hands": {}}, "unknown key 'hands'"),
    ],
)
def test_bad_geometry_is_named(data, message):
    with pytest.raises(KinematicsError, match=message):
        HandGeometry.from_dict(data, where="lab.toml")


def test_config_shapes_are_checked():
    with pytest.raises(KinematicsError, match=r"theta must have shape \(6,\)"):
        HandConfig(np.zeros(3), np.zeros(6), np.zeros(5))
