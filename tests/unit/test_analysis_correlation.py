"""Correlation equals scipy.stats.pearsonr; alignment by stage marks; resampling keeps long holes empty."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.stats import pearsonr

from analysis.correlation import align, pearson, resample, sliding_pearson
from analysis.runfolder import Stage


@pytest.fixture
def pair():
    rng = np.random.default_rng(11)
    a = rng.normal(size=60)
    return a, 0.6 * a + rng.normal(size=60)


def test_pearson_equals_scipy(pair):
    a, b = pair
    ref = pearsonr(a, b)
    got = pearson(a, b)
    assert got.r == pytest.approx(ref.statistic, rel=1e-12)
    assert got.p_value == pytest.approx(ref.pvalue, rel=1e-9)
    assert got.n == 60


def test_pearson_over_common_samples(pair):
    a, b = pair
    a, b = a.copy(), b.copy()
    a[[3, 7]] = np.nan
    b[[7, 20]] = np.nan
    keep = np.ones(60, dtype=bool)
    keep[[3, 7, 20]] = False
    assert pearson(a, b).r == pytest.approx(pearsonr(a[keep], b[keep]).statistic, rel=1e-12)
    assert pearson(a, b).n == 57


def test_pearson_of_a_constant_is_nan_with_a_reason_and_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = pearson(np.ones(10), np.arange(10.0))
        near = pearson(np.full(10, 5.0) + np.arange(10) * 1e-15, np.arange(10.0))
    assert math.isnan(c.r) and "constant" in c.note
    assert math.isnan(near.r) and "constant" in near.note
    few = pearson(np.array([1.0, 2.0, np.nan]), np.array([1.0, 3.0, 2.0]))
    assert math.isnan(few.r) and "fewer than 3" in few.note


def test_sliding_pearson_equals_scipy_per_window(pair):
    a, b = pair
    centres, r = sliding_pearson(a, b, 10)
    assert r.size == 51 and centres[0] == pytest.approx(4.5)
    for i in (0, 17, 50):
        assert r[i] == pytest.approx(pearsonr(a[i : i + 10], b[i : i + 10]).statistic, rel=1e-12)


def test_align_by_common_stages():
    robot = [Stage("rest", 0, 1), Stage("grasp", 1, 4), Stage("release", 4, 10)]
    human = [Stage("rest", 0, 2), Stage("grasp", 2, 3), Stage("release", 3, 5)]
    al = align(robot, (0.0, 10.0), human, (0.0, 5.0))
    assert al.aligned_stages == ("grasp", "release")
    # The robot axis is normalised linearly; human stage starts land on the robot's.
    assert al.robot_tau(np.array([1.0, 4.0, 10.0])) == pytest.approx([0.1, 0.4, 1.0])
    assert al.human_tau(np.array([2.0, 3.0, 5.0])) == pytest.approx([0.1, 0.4, 1.0])
    # Piecewise linear in between: human 2.5 s is halfway through its grasp → τ 0.25.
    assert al.human_tau(np.array([2.5])) == pytest.approx([0.25])
    assert al.human_time(np.array([0.25])) == pytest.approx([2.5])


def test_align_without_common_stages_is_linear():
    al = align([Stage("rest", 0, 10)], (0.0, 10.0), [], (2.0, 6.0))
    assert al.aligned_stages == ()
    assert al.human_tau(np.array([2.0, 4.0, 6.0])) == pytest.approx([0.0, 0.5, 1.0])
    assert "linearly" in al.note


def test_resample_keeps_long_holes_empty():
    t = np.arange(10.0)
    y = t * 2.0
    y[4:7] = np.nan  # valid neighbours 3 and 7: a 4 s hole
    q = np.array([1.5, 5.0, 8.5])
    out = resample(t, y, q, max_gap_s=2.0)
    assert out[0] == pytest.approx(3.0) and math.isnan(out[1]) and out[2] == pytest.approx(17.0)
    out = resample(t, y, q, max_gap_s=5.0)
    assert out[1] == pytest.approx(10.0)  # linear between (3, 6) and (7, 14)
    assert math.isnan(resample(t, y, np.array([-1.0]), 2.0)[0])


def test_sliding_pearson_needs_half_a_window_of_values(pair):
    a, b = pair
    a = a.copy()
    a[20:27] = np.nan
    _, r = sliding_pearson(a, b, 10)
    # Start 17: samples 17..26, of which 20..26 are missing → 3 valid < 5: NaN.
    assert np.isnan(r[17])
    # Start 12: samples 12..21, 20 and 21 missing → 8 valid: Pearson of those 8.
    keep = [i for i in range(12, 22) if i not in (20, 21)]
    assert r[12] == pytest.approx(pearsonr(a[keep], b[keep]).statistic, rel=1e-12)
    _, r = sliding_pearson(a, b, 10, min_valid=3)
    assert np.isfinite(r[17])
