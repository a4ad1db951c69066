"""Branch fits, R², hysteresis width and lag against hand-computed examples and a known play operator."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.config import PressureAngleConfig
from analysis.pressure_angle import (
    BranchFit,
    analyse_channel,
    binned_hysteresis,
    command_lag,
    fit_branch,
    hysteresis_width,
)


def test_linear_fit_r2_worked_example():
    # Points (0,0), (1,1), (2,1): slope 1/2, intercept 1/6; SS_res = 1/6, SS_tot = 2/3 → R² = 0.75.
    fit = fit_branch(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 1.0]), 1, min_points=3)
    assert fit is not None
    assert fit.coefficients == pytest.approx([0.5, 1.0 / 6.0])
    assert fit.r2 == pytest.approx(0.75)


def test_exact_quadratic_is_recovered():
    p = np.linspace(0, 60, 30)
    fit = fit_branch(p, 0.01 * p**2 + 0.5 * p + 2.0, 2, min_points=8)
    assert fit.coefficients == pytest.approx([0.01, 0.5, 2.0])
    assert fit.r2 == pytest.approx(1.0)
    assert fit.pressure_range_kpa == (0.0, 60.0)


def test_too_few_points_no_fit():
    assert fit_branch(np.arange(5.0), np.arange(5.0), 1, min_points=8) is None


def test_hysteresis_width_of_parallel_lines():
    load = BranchFit(np.array([1.0, 0.0]), 1.0, 10, (0.0, 50.0))
    unload = BranchFit(np.array([1.0, 10.0]), 1.0, 10, (10.0, 60.0))
    assert hysteresis_width(load, unload) == pytest.approx((10.0, 10.0))
    # Fanning lines: gap 0 at 0 kPa, 20 at 40 kPa → max 20, mean 10.
    unload = BranchFit(np.array([1.5, 0.0]), 1.0, 10, (0.0, 40.0))
    assert hysteresis_width(load, unload) == pytest.approx((20.0, 10.0))
    apart = BranchFit(np.array([1.0, 0.0]), 1.0, 10, (70.0, 80.0))
    assert all(np.isnan(hysteresis_width(load, apart)))


def test_command_lag_finds_the_shift():
    t = np.arange(200) * 0.05
    cmd = np.sin(t * 1.3) + 0.3 * np.sin(t * 3.1)
    resp = np.roll(cmd, 7)
    resp[:7] = np.nan
    lag, r = command_lag(t, cmd, resp, max_lag_s=1.0)
    assert lag == pytest.approx(0.35)
    assert r == pytest.approx(1.0)


def _play(p, r):
    y, prev = np.empty_like(p), 0.0
    for i, v in enumerate(p):
        prev = max(v - r, min(v + r, prev))
        y[i] = prev
    return y


def test_play_operator_loop():
    # Slow triangle 0 → 60 → 0 kPa twice; bending = play operator of half-width 5 kPa, gain 1 °/kPa:
    # the loading branch is θ = p − 5, the unloading θ = p + 5, so the branches are 10° apart.
    t = np.arange(0, 24, 0.05)
    p = 60 * (1 - np.abs((t % 12) / 6 - 1))
    theta = _play(p, 5.0)
    cfg = PressureAngleConfig(degree=1, min_rate_kpa_s=1.0, max_lag_s=2.0)
    loop = analyse_channel("F1", t, p, p, theta, cfg, window=5)
    assert loop.loading is not None and loop.unloading is not None
    rising = np.gradient(p) > 0
    # Apart from the turning points the branches are where the pressure rises / falls.
    assert np.mean(loop.loading_mask[rising]) > 0.95
    assert np.mean(loop.unloading_mask[~rising]) > 0.95
    # The flat reversal sections bias the linear fits a little; the width is within 20 % of 10°.
    assert loop.hysteresis_mean_deg == pytest.approx(10.0, rel=0.2)
    # Binned means see the branches directly.
    assert loop.hysteresis_binned_deg == pytest.approx(10.0, rel=0.1)
    assert loop.loading.r2 > 0.98 and loop.unloading.r2 > 0.98
    assert loop.notes == ()


def test_binned_hysteresis_worked_example():
    # Loading θ = p, unloading θ = p + 4 on 0..10 kPa, sampled densely: every bin's gap is 4°.
    p = np.linspace(0, 10, 101)
    assert binned_hysteresis(p, p, p, p + 4.0) == pytest.approx(4.0)
    # A gap that grows to 6° at the top: the largest bin (9..10 kPa) has mean gap 0.6·9.5 = 5.7°.
    assert binned_hysteresis(p, p, p, 1.6 * p) == pytest.approx(0.6 * 9.5, abs=0.05)
    # No common pressure range: undefined.
    assert np.isnan(binned_hysteresis(p, p, p + 20.0, p))
