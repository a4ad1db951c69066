"""Workspace database and mapping: round trips from random reachable configurations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from kinematics import FINGERS, HandModel
from kinematics.mapping import FingerObservation, HandMapper
from kinematics.workspace import WorkspaceDatabase, even_grid

MODEL = HandModel()
DATABASE = WorkspaceDatabase.build(MODEL, 4000)
#: Below this bending a finger is nearly straight and its deflection φ is (physically) unobservable.
PHI_OBSERVABLE = np.radians(10.0)

seeds = st.integers(0, 2**32 - 1)


def observe(config, directions=True, slopes=True):
    pose = MODEL.forward(config)
    obs = {}
    for i, f in enumerate(FINGERS):
        obs[f] = FingerObservation(
            pose.tips[i],
            pose.tip_directions[i] if directions else None,
            float(pose.thumb_slopes[i - 4]) if (slopes and i >= 4) else None,
        )
    return obs


def true_params(config, i):
    return config.finger_params(i, MODEL.palm_index[i])


def test_even_grid_has_one_step_and_the_requested_size():
    bounds = np.radians([[-10, 30], [-15, 15], [-60, 110]])
    grid = even_grid(bounds, 4000)
    assert abs(grid.size - 4000) / 4000 < 0.06
    assert np.ptp(grid.step) / grid.step.mean() < 0.1  # the same spacing in every parameter
    pts = grid.points()
    np.testing.assert_allclose(pts.min(axis=0), bounds[:, 0])
    np.testing.assert_allclose(pts.max(axis=0), bounds[:, 1])
    for n in (1, 10, 1000, 123_456):
        assert abs(even_grid(bounds, n).size - n) <= max(0.25 * n, 3)


def test_database_tips_are_forward_kinematics():
    for i, f in enumerate(FINGERS):
        t = DATABASE[f]
        pick = np.random.default_rng(i).choice(len(t), 20)
        tips, dirs = MODEL.finger_tips(f, t.params[pick])
        np.testing.assert_allclose(t.tips[pick], tips)
        np.testing.assert_allclose(t.directions[pick], dirs)
        assert np.isfinite(t.slopes).all() == (f in ("F5", "F6"))


def test_arrays_round_trip_and_staleness():
    arrays = DATABASE.to_arrays()
    back = WorkspaceDatabase.from_arrays(arrays)
    assert back.matches(MODEL, 4000)
    assert not back.matches(MODEL, 5000)
    for f in FINGERS:
        np.testing.assert_array_equal(back[f].tips, DATABASE[f].tips)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seeds)
@example(96590)  # the worst case found: F5 1.80 steps off in one angle
def test_database_lookup_is_within_the_grid_resolution(seed):
    """Without refinement, every angle comes back within the grid's resolution.

    The nearest database tip (in position and direction) is not always the nearest grid point in angle
    space — the map from angles to tips is skewed — so "within the resolution" is 2 grid steps: over
    seeds 0..2999 the worst finger was 1.35 steps off (p99.9 1.20), and Hypothesis found a thumb 1.80
    steps off (seed 96590, kept as an example); the refinement then recovers the angles (next test).
    """
    config = MODEL.random_config(np.random.default_rng(seed))
    fit = HandMapper(MODEL, DATABASE, refine=False).map_hand(observe(config))
    for i, f in enumerate(FINGERS):
        err = np.abs(fit.fingers[f].db_params - true_params(config, i)) / DATABASE[f].grid.step
        if abs(config.theta[i]) < PHI_OBSERVABLE:
            err[1] = 0.0
        assert np.all(err <= 2.0), (f, err)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seeds)
def test_refinement_recovers_the_angles(seed):
    config = MODEL.random_config(np.random.default_rng(seed))
    fit = HandMapper(MODEL, DATABASE).map_hand(observe(config))
    assert fit.ok
    for i, f in enumerate(FINGERS):
        ff = fit.fingers[f]
        assert ff.quality == "good"
        assert ff.residual_mm < 0.01
        assert abs(np.degrees(ff.theta - config.theta[i])) < 0.05
        assert abs(np.degrees(ff.palm - true_params(config, i)[0])) < 0.05
        if abs(config.theta[i]) >= PHI_OBSERVABLE:
            assert abs(np.degrees(ff.phi - config.phi[i])) < 0.05
    np.testing.assert_allclose(np.degrees(fit.config.palm), np.degrees(config.palm), atol=0.05)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seeds)
def test_refinement_from_positions_of_the_long_fingers_alone(seed):
    """Positions only (no directions): the shared palm angle still ties F1–F4 down."""
    config = MODEL.random_config(np.random.default_rng(seed), margin=0.05)
    obs = {f: o for f, o in observe(config, directions=False).items() if f in FINGERS[:4]}
    fit = HandMapper(MODEL, DATABASE).map_hand(obs)
    for i, f in enumerate(FINGERS[:4]):
        assert fit.fingers[f].residual_mm < 0.01
        assert abs(np.degrees(fit.fingers[f].theta - config.theta[i])) < 0.05
    assert fit.fingers["F5"].quality == "missing"
    assert np.isnan(fit.config.palm[0]) and not fit.palm_ok[0]


def test_paper_thumb_strategy_picks_by_slope():
    """F5/F6 with only the y–z position and the slope: candidates in a y–z circle, closest slope."""
    config = MODEL.random_config(np.random.default_rng(11), margin=0.1)
    obs = observe(config, directions=False)
    mapper = HandMapper(MODEL, DATABASE, refine=False)
    for f in ("F5", "F6"):
        index = mapper.lookup(f, obs[f])
        table = DATABASE[f]
        radius = mapper.thumb_radius_mm(f)
        yz = np.linalg.norm(table.tips[:, 1:3] - obs[f].tip_mm[1:3], axis=1)
        inside = np.flatnonzero(yz <= radius)
        assert index in inside or len(inside) == 0
        if len(inside):
            best = np.min(np.abs(np.angle(np.exp(2j * (table.slopes[inside] - obs[f].slope_rad)))) / 2)
            mine = abs(np.angle(np.exp(2j * (table.slopes[index] - obs[f].slope_rad)))) / 2
            assert mine <= best + np.radians(0.5)


def test_unreachable_target_is_reported_not_guessed():
    config = MODEL.random_config(np.random.default_rng(3), margin=0.1)
    obs = observe(config)
    obs["F2"] = FingerObservation(obs["F2"].tip_mm + np.array([0.0, 0.0, 60.0]), obs["F2"].direction)
    fit = HandMapper(MODEL, DATABASE).map_hand(obs)
    bad = fit.fingers["F2"]
    assert not bad.ok and bad.quality == "unreachable"
    assert bad.residual_mm > 10 and "mm from the measured one" in bad.reason
    assert np.isnan(fit.config.theta[1])
    # The other fingers on the same palm actuator are not dragged along.
    for i in (0, 2, 3):
        assert fit.fingers[FINGERS[i]].ok
        assert abs(np.degrees(fit.config.theta[i] - config.theta[i])) < 0.05


def test_missing_and_nan_tips_are_missing():
    config = MODEL.random_config(np.random.default_rng(4))
    obs = observe(config)
    obs["F3"] = FingerObservation(np.array([np.nan, 0.0, 0.0]))
    del obs["F6"]
    fit = HandMapper(MODEL, DATABASE).map_hand(obs)
    assert fit.fingers["F3"].quality == "missing" and fit.fingers["F6"].quality == "missing"
    assert fit.fingers["F1"].ok and not fit.ok


def test_mapper_refuses_a_database_of_another_geometry():
    from kinematics import HandGeometry

    other = HandModel(HandGeometry.from_dict({"fingers": {"F1": {"length_mm": 80.0}}}))
    with pytest.raises(ValueError, match="another hand geometry"):
        HandMapper(other, DATABASE)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seeds)
def test_the_joint_lookup_of_all_fingers_is_each_fingers_own(seed):
    """map_hand looks all fingers with a direction up in one query; it picks what lookup() picks alone."""
    rng = np.random.default_rng(seed)
    obs = observe(MODEL.random_config(rng))
    # off the database's points, so the neighbours' weighting matters too
    obs = {
        f: FingerObservation(o.tip_mm + rng.normal(0, 1.0, 3), o.direction, o.slope_rad)
        for f, o in obs.items()
    }
    mapper = HandMapper(MODEL, DATABASE, refine=False)
    fit = mapper.map_hand(obs)
    for f in FINGERS:
        index, start = mapper._search(f, obs[f])
        assert fit.fingers[f].db_index == index == mapper.lookup(f, obs[f])
    together = mapper._search_posed(list(FINGERS), obs)
    for f, (index, start) in zip(FINGERS, together, strict=True):
        alone = mapper._search(f, obs[f])
        assert index == alone[0]
        np.testing.assert_allclose(start, alone[1], rtol=0, atol=1e-12)
