"""The live view's drawn columns: the pressure gauge and the trace of the last seconds."""

from __future__ import annotations

import numpy as np

from tui.widgets.channels import BARS, LIT, LIT_NEAR_LIMIT, MIN_TRACE_SPAN_KPA, gauge, trace


def test_noise_draws_a_flat_trace_and_a_step_fills_the_height() -> None:
    rng = np.random.default_rng(0)
    noise = 50.0 + rng.normal(0.0, 0.1, 200)  # a few tenths of a kPa: sensor noise at a steady pressure
    drawn = trace(noise, 30)
    assert set(drawn) <= set(BARS[:2]), f"noise must not fill the trace's height: {drawn}"
    step = np.r_[np.zeros(100), np.full(100, 80.0)]
    drawn = trace(step, 30)
    assert drawn[0] == BARS[0] and drawn[-1] == BARS[-1]
    assert MIN_TRACE_SPAN_KPA > 0.4 * 4  # well above the noise of the simulated sensors (0.1 kPa σ)


def test_a_gauge_near_its_limit_reads_without_colour() -> None:
    normal = gauge(50.0, -60.0, 150.0, 21).plain
    near = gauge(145.0, -60.0, 150.0, 21).plain
    assert LIT_NEAR_LIMIT not in normal and set(normal) == {LIT}
    assert LIT_NEAR_LIMIT in near, "near the limit the lit part is drawn with another glyph"
    assert len(near) == len(normal) == 21
    assert gauge(float("nan"), -60.0, 150.0, 21).plain == LIT * 21


def test_each_log_line_names_its_clock_and_draws_them_apart() -> None:
    from tui.model import LogLine
    from tui.screens.live import _log_text

    trial = _log_text(LogLine(3.25, "mark", "mark grasp", "trial"))
    session = _log_text(LogLine(75.1, "state", "IDLE → ARMED", "session"))
    assert trial.plain == "trial       3.25 s  mark grasp"
    assert session.plain == "session    75.10 s  IDLE → ARMED"
    assert trial.style != session.style, "the two clocks must look different, not only read differently"
