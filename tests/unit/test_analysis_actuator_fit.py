"""The frame times a law is fitted at (analysis.actuator_fit.frame_times): the exposure where the camera
stamped the frames, the arrival where it did not."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from analysis.actuator_fit import frame_times


def test_stamped_frames_are_fitted_at_their_exposure_and_the_others_at_the_median_delay():
    arrival = np.arange(10, dtype=float) * 0.1 + 0.3
    exposure = arrival - np.array([0.1, 0.2, 0.1, 0.1, 0.3, 0.1, 0.1, 0.1, 0.1, 0.1])
    exposure[[2, 7]] = np.nan  # e.g. stamps damaged in transport
    t = frame_times(SimpleNamespace(time_s=arrival, exposure_s=exposure))
    np.testing.assert_allclose(t[[0, 1, 4]], exposure[[0, 1, 4]])
    np.testing.assert_allclose(t[[2, 7]], arrival[[2, 7]] - 0.1)  # the stamped frames' median delay


def test_a_run_without_stamps_or_with_few_is_fitted_at_the_arrival():
    arrival = np.arange(10, dtype=float) * 0.1
    assert frame_times(SimpleNamespace(time_s=arrival, exposure_s=None)) is arrival
    few = np.full(10, np.nan)
    few[:3] = arrival[:3] - 0.05
    np.testing.assert_array_equal(frame_times(SimpleNamespace(time_s=arrival, exposure_s=few)), arrival)
