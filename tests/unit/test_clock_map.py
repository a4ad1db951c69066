"""hal.clock_map: a camera's own clock mapped to ours by the frames' least delay, through drift, jitter and a
jump of the camera's clock."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.clock_map import WINDOW, ClockMap


@settings(max_examples=60, deadline=None)
@given(
    offset_s=st.floats(-1e6, 1e6),
    least_ms=st.floats(0.5, 30.0),
    jitter_ms=st.floats(0.1, 50.0),
    drift_ppm=st.floats(-100.0, 100.0),
    seed=st.integers(0, 2**31),
)
def test_mapped_exposures_are_late_by_the_least_delay_only(offset_s, least_ms, jitter_ms, drift_ppm, seed):
    rng = np.random.default_rng(seed)
    clock = ClockMap()
    period_ns = 33_333_333
    errors = []
    for k in range(2 * WINDOW):
        exposed = 10**12 + k * period_ns  # our clock
        stamp = int(exposed * (1 + drift_ppm * 1e-6) + offset_s * 1e9)  # the camera's, drifting
        delay = int((least_ms + rng.exponential(jitter_ms)) * 1e6)
        mapped = clock.map(stamp, exposed + delay)
        assert mapped <= exposed + delay  # never after the frame arrived
        errors.append(mapped - exposed)
    late = np.array(errors[WINDOW:]) / 1e6  # ms, once a window of frames has been seen
    # the least delay, give or take the drift over the window and how near the window's quickest frame came
    drift_ms = abs(drift_ppm) * 1e-6 * WINDOW * period_ns / 1e6
    assert late.min() >= least_ms - drift_ms - 1e-3
    assert np.median(late) <= least_ms + 0.05 * jitter_ms + drift_ms + 1e-3
    assert clock.restarts == 0


def test_a_camera_clock_set_back_starts_the_map_again():
    clock = ClockMap()
    for k in range(50):
        clock.map(5 * 10**15 + k * 10**7, 10**12 + k * 10**7 + 2_000_000)
    # the camera restarted: its clock is near zero now
    got = clock.map(3 * 10**9, 10**12 + 51 * 10**7 + 2_000_000)
    assert clock.restarts == 1
    assert got == 10**12 + 51 * 10**7 + 2_000_000  # its first frame: no delay known yet
    assert clock.map(3 * 10**9 + 10**7, 10**12 + 52 * 10**7 + 5_000_000) == 10**12 + 52 * 10**7 + 2_000_000
