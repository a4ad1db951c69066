"""The efficacy coefficients against worked examples computed by hand (paper Eqs. 3–7 and the strip)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.efficacy import grasp_coefficients, index_weights, single_coefficient, total_coefficient
from analysis.errors import AnalysisError


def test_single_coefficient_increasing_index():
    # Bending, impermissible 0°, satisfactory 90°: q = x/90 + 1.
    q = single_coefficient([0.0, 45.0, 90.0, 30.0], 0.0, 90.0)
    assert q == pytest.approx([1.0, 1.5, 2.0, 1.0 + 1.0 / 3.0])


def test_single_coefficient_decreasing_index():
    # Distance, impermissible 100 mm, satisfactory 50 mm: (75 − 100)/(50 − 100) + 1 = 1.5.
    q = single_coefficient([100.0, 75.0, 50.0, 60.0], 100.0, 50.0)
    assert q == pytest.approx([1.0, 1.5, 2.0, 1.8])


def test_single_coefficient_elementwise_over_frames_and_indexes():
    x = np.array([[0.0, 100.0], [45.0, 75.0], [90.0, 50.0]])
    q = single_coefficient(x, [0.0, 100.0], [90.0, 50.0])
    assert q.shape == (3, 2)
    assert q == pytest.approx(np.array([[1.0, 1.0], [1.5, 1.5], [2.0, 2.0]]))


def test_out_of_range_is_clipped_by_default_and_raw_on_request():
    # 120 mm is worse than impermissible (100), 40 mm better than satisfactory (50).
    assert single_coefficient([120.0, 40.0], 100.0, 50.0) == pytest.approx([1.0, 2.0])
    # Raw Eq. 3: (120 − 100)/(−50) + 1 = 0.6; (40 − 100)/(−50) + 1 = 2.2.
    assert single_coefficient([120.0, 40.0], 100.0, 50.0, clip=False) == pytest.approx([0.6, 2.2])


def test_nan_input_gives_nan_for_that_element_only():
    q = single_coefficient([np.nan, 45.0], 0.0, 90.0)
    assert math.isnan(q[0]) and q[1] == pytest.approx(1.5)


def test_zero_range_raises_naming_the_index():
    with pytest.raises(AnalysisError, match="F2_bending"):
        single_coefficient([[1.0, 2.0]], [0.0, 5.0], [90.0, 5.0], names=["F1_bending", "F2_bending"])


def test_index_weights_worked_example():
    # Ranges 90°, 60° and |50 − 100| = 50 mm; sum 200.
    w = index_weights([0.0, 0.0, 100.0], [90.0, 60.0, 50.0])
    assert w == pytest.approx([0.45, 0.30, 0.25])
    assert w.sum() == pytest.approx(1.0)


def test_index_weights_all_zero_raises():
    with pytest.raises(AnalysisError, match="zero range"):
        index_weights([1.0, 2.0], [1.0, 2.0])


def test_total_coefficient_worked_examples():
    # (2^0.5 · 1.5^0.5)^(1/(2·1)) = 3^(1/4)
    assert total_coefficient([[2.0, 1.5]], [0.5, 0.5]) == pytest.approx([3.0**0.25])
    # Weights that do not sum to one: (2^1 · 2^2)^(1/(2·3)) = 2^(1/2)
    assert total_coefficient([[2.0, 2.0]], [1.0, 2.0]) == pytest.approx([math.sqrt(2.0)])
    # All indexes impermissible: Q = 1.
    assert total_coefficient(np.ones((4, 3)), [0.2, 0.3, 0.5]) == pytest.approx(np.ones(4))


def test_total_coefficient_nan_frame_and_shape_errors():
    q = total_coefficient([[2.0, np.nan], [2.0, 2.0]], [0.5, 0.5])
    assert math.isnan(q[0]) and q[1] == pytest.approx(2.0**0.5)
    with pytest.raises(AnalysisError, match=r"shape \(frames, 2\)"):
        total_coefficient([[1.0, 1.0, 1.0]], [0.5, 0.5])
    with pytest.raises(AnalysisError, match="≤ 0"):
        total_coefficient([[-0.5, 1.0]], [0.5, 0.5])


QSF, QSR = [[2.0, 1.5]], [[1.8]]
QBF, QBR = [[1.2, 1.4]], [[1.6]]
WF, WR = [0.3, 0.2], [0.5]  # W = 1


def test_grasp_coefficients_single_direction_status():
    q_s, q_b, q = grasp_coefficients(QSF, QSR, QBF, QBR, WF, WR, 0)
    expect_s = (2.0**0.3 * 1.5**0.2 * 1.8**0.5) ** (1 / 1.0) - 1.0
    expect_b = (1.2**0.3 * 1.4**0.2 * 1.6**0.5) ** (1 / 1.0) - 1.0
    assert q_s == pytest.approx([expect_s])
    assert q_b == pytest.approx([expect_b])
    assert q == pytest.approx([expect_s + expect_b])
    assert expect_s == pytest.approx(0.79128, abs=1e-4)


def test_grasp_coefficients_bidirectional_status_drops_the_other_direction():
    q_s, q_b, q = grasp_coefficients(QSF, QSR, QBF, QBR, WF, WR, 1)
    # s = 1: (q_S,R − 1·(q_S,R − 1)) = 1 and (q_B,F − (q_B,F − 1)) = 1.
    expect_s = 2.0**0.3 * 1.5**0.2 - 1.0
    expect_b = 1.6**0.5 - 1.0
    assert q_s == pytest.approx([expect_s])
    assert q_b == pytest.approx([expect_b])
    assert q == pytest.approx([expect_s + expect_b])


def test_grasp_coefficients_weights_not_summing_to_one():
    # W = 2 + 2 = 4; s = 0: Q_S = (2^2 · 2^2)^(1/4) − 1 = 1.
    q_s, _, _ = grasp_coefficients([[2.0]], [[2.0]], [[1.0]], [[1.0]], [2.0], [2.0], 0)
    assert q_s == pytest.approx([1.0])


def test_grasp_coefficients_per_frame_status():
    q_sf = np.array(QSF * 2)
    q_sr = np.array(QSR * 2)
    q_bf = np.array(QBF * 2)
    q_br = np.array(QBR * 2)
    q_s, q_b, _ = grasp_coefficients(q_sf, q_sr, q_bf, q_br, WF, WR, np.array([0, 1]))
    assert q_s == pytest.approx([2.0**0.3 * 1.5**0.2 * 1.8**0.5 - 1.0, 2.0**0.3 * 1.5**0.2 - 1.0])
    assert q_b == pytest.approx([1.2**0.3 * 1.4**0.2 * 1.6**0.5 - 1.0, 1.6**0.5 - 1.0])


def test_grasp_coefficients_at_worst_are_zero_and_at_best_one():
    ones = np.ones((1, 2))
    q_s, q_b, q = grasp_coefficients(ones, ones[:, :1], ones, ones[:, :1], WF, WR, 0)
    assert q_s == pytest.approx([0.0]) and q_b == pytest.approx([0.0]) and q == pytest.approx([0.0])
    twos = 2 * ones
    q_s, _, _ = grasp_coefficients(twos, twos[:, :1], twos, twos[:, :1], WF, WR, 0)
    assert q_s == pytest.approx([1.0])  # (2^W)^(1/W) − 1


def test_grasp_coefficients_without_reverse_indexes():
    q_s, q_b, _ = grasp_coefficients([[2.0]], np.zeros((1, 0)), [[1.5]], np.zeros((1, 0)), [1.0], [], 0)
    assert q_s == pytest.approx([1.0]) and q_b == pytest.approx([0.5])


def test_grasp_coefficients_nan_reverse_ignored_in_bidirectional_qs():
    q_s, _, _ = grasp_coefficients(QSF, [[np.nan]], QBF, QBR, WF, WR, 1)
    assert q_s == pytest.approx([2.0**0.3 * 1.5**0.2 - 1.0])
    q_s, _, _ = grasp_coefficients(QSF, [[np.nan]], QBF, QBR, WF, WR, 0)
    assert math.isnan(q_s[0])


@pytest.mark.parametrize("s", [2, 0.5, -1])
def test_grasp_coefficients_rejects_other_status_values(s):
    with pytest.raises(AnalysisError, match="s must be 0"):
        grasp_coefficients(QSF, QSR, QBF, QBR, WF, WR, s)


def test_grasp_coefficients_rejects_mismatched_shapes():
    with pytest.raises(AnalysisError, match="frames"):
        grasp_coefficients([[2.0, 1.5], [2.0, 1.5]], QSR, QBF, QBR, WF, WR, 0)
    with pytest.raises(AnalysisError, match="q_single_front"):
        grasp_coefficients([[2.0]], QSR, QBF, QBR, WF, WR, 0)
    with pytest.raises(AnalysisError, match="array of 1 values"):
        grasp_coefficients(QSF, QSR, QBF, QBR, WF, WR, [0, 1])
