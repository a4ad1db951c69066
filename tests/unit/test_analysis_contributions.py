"""Finger contributions against a hand-computed example."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.contributions import mean_bending, shares, shares_by_stage


def test_shares_worked_example():
    # Means of |θ|: F1 (10 + 30)/2 = 20; F2 |−20| = 20; F3 60 (the NaN frame skipped). Total 100.
    angles = {"F1": np.array([10.0, 30.0]), "F2": np.array([-20.0, -20.0]), "F3": np.array([60.0, np.nan])}
    assert shares(angles) == pytest.approx({"F1": 0.2, "F2": 0.2, "F3": 0.6})


def test_shares_by_stage():
    angles = {"F1": np.array([0.0, 10.0, 30.0, 30.0]), "F2": np.array([0.0, 30.0, 10.0, 10.0])}
    labels = np.array(["rest", "grasp", "hold", "hold"], dtype=object)
    out = shares_by_stage(angles, labels, ["grasp", "hold"])
    assert out["grasp"] == pytest.approx({"F1": 0.25, "F2": 0.75})
    assert out["hold"] == pytest.approx({"F1": 0.75, "F2": 0.25})


def test_no_bending_gives_nan_shares():
    out = shares({"F1": np.zeros(3), "F2": np.zeros(3)})
    assert all(math.isnan(v) for v in out.values())
    assert math.isnan(mean_bending(np.array([np.nan, np.nan])))


def test_finger_without_values_is_left_out():
    out = shares({"F1": np.array([10.0]), "F2": np.array([np.nan])})
    assert out["F1"] == pytest.approx(1.0) and math.isnan(out["F2"])
