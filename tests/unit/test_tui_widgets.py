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


def test_a_trace_has_one_cell_per_share_of_the_history_as_numpy_splits_it() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 7, 29, 30, 31, 1000):
        for width in (1, 4, 30, 80):
            data = rng.normal(20.0, 8.0, n)
            cells = trace(data, width)
            assert len(cells) == min(width, n)
            # each cell the largest value of its share of np.array_split, on the trace's own scale
            lo, extent = data.min(), max(data.max() - data.min(), MIN_TRACE_SPAN_KPA)
            want = [max(b) for b in np.array_split(data, min(width, n))]
            assert cells == "".join(BARS[min(int((v - lo) / extent * 7), 7)] for v in want)
    assert trace([], 30) == "" and trace([1.0, 2.0], 0) == ""


def test_the_banner_shows_a_run_folder_on_one_line_with_its_name() -> None:
    from pathlib import Path

    from tui.app import banner_path

    deep = "/tmp/pytest-of-root/pytest-1/popen-gw0/test_the_finished_screen_says_0/runs/20261217-210204-grasp"
    assert banner_path(deep) == "…/runs/20261217-210204-grasp"
    assert banner_path(Path.cwd() / "runs" / "20261217-grasp") == "runs/20261217-grasp"
    assert banner_path(Path.home() / "data" / "x") == "~/data/x"
    assert banner_path("/srv/r/x") == "/srv/r/x"
