"""Savitzky–Golay smoothing equals scipy's, with the documented gap rule."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter

from analysis.errors import AnalysisError
from analysis.smoothing import nan_runs, smooth


@pytest.fixture
def series():
    rng = np.random.default_rng(3)
    return np.cumsum(rng.normal(0, 1, 80))


@pytest.mark.parametrize(("window", "order"), [(11, 1), (7, 1), (15, 2)])
def test_without_gaps_equals_scipy(series, window, order):
    out = smooth(series, window, order)
    np.testing.assert_array_equal(out.values, savgol_filter(series, window, order))
    assert out.segments == [(0, 80)] and not out.bridged.any()


def test_short_hole_is_bridged_linearly_then_filtered(series):
    y = series.copy()
    y[30:32] = np.nan
    out = smooth(y, 11, 1, bridge_max_frames=2)
    filled = series.copy()
    filled[30] = series[29] + (series[32] - series[29]) / 3
    filled[31] = series[29] + 2 * (series[32] - series[29]) / 3
    np.testing.assert_allclose(out.values, savgol_filter(filled, 11, 1), rtol=0, atol=1e-12)
    assert np.flatnonzero(out.bridged).tolist() == [30, 31]


def test_long_hole_splits_the_series(series):
    y = series.copy()
    y[40:50] = np.nan
    out = smooth(y, 11, 1, bridge_max_frames=2)
    assert out.segments == [(0, 40), (50, 80)]
    assert np.isnan(out.values[40:50]).all()
    np.testing.assert_array_equal(out.values[:40], savgol_filter(series[:40], 11, 1))
    np.testing.assert_array_equal(out.values[50:], savgol_filter(series[50:], 11, 1))
    assert not out.bridged.any()


def test_leading_and_trailing_holes_stay_empty(series):
    y = series.copy()
    y[:2] = np.nan
    y[-1] = np.nan
    out = smooth(y, 11, 1)
    assert np.isnan(out.values[:2]).all() and np.isnan(out.values[-1])
    np.testing.assert_array_equal(out.values[2:-1], savgol_filter(series[2:-1], 11, 1))


def test_short_segment_uses_the_largest_odd_window_that_fits(series):
    y = np.full(30, np.nan)
    y[5:11] = series[:6]  # six frames: window 5
    out = smooth(y, 11, 1)
    np.testing.assert_array_equal(out.values[5:11], savgol_filter(series[:6], 5, 1))


def test_segment_too_short_for_the_order_is_left_raw():
    y = np.array([np.nan, np.nan, np.nan, 4.0, np.nan, np.nan, np.nan])
    out = smooth(y, 11, 1)
    assert out.values[3] == 4.0 and np.isnan(np.delete(out.values, 3)).all()


def test_bad_window_raises():
    with pytest.raises(AnalysisError, match="odd"):
        smooth(np.zeros(20), 10, 1)
    with pytest.raises(AnalysisError, match="1-D"):
        smooth(np.zeros((4, 4)), 3, 1)


def test_nan_runs():
    assert nan_runs(np.array([1, 1, 0, 1, 0, 0, 1], dtype=bool)) == [(0, 2), (3, 4), (6, 7)]
    assert nan_runs(np.zeros(3, dtype=bool)) == []
