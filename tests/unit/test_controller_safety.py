"""Interlocks, the control law and frame–pressure pairing, one class at a time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hal
from controller.control import ChannelController
from controller.safety import SafetyMonitor
from controller.sync import SampleHistory
from controller.trial import ChannelControl

RIG = hal.load_rig(Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml")


def test_shape_clamps_to_limits_and_slew():
    s = SafetyMonitor(RIG)
    prev = np.zeros(9)
    out = s.shape(np.full(9, 1000.0), prev, 0.01)
    np.testing.assert_allclose(out, np.array(RIG.max_slew_kpa_s) * 0.01)
    cmd = prev
    for _ in range(1000):
        cmd = s.shape(np.full(9, 1000.0), cmd, 0.01)
    np.testing.assert_allclose(cmd, RIG.p_max_kpa)
    assert s.shape(np.full(9, -1000.0), np.array(RIG.p_min_kpa), 0.01).tolist() == RIG.p_min_kpa


def test_over_and_under_pressure_trip_with_the_channel():
    s = SafetyMonitor(RIG, margin_kpa=5.0)
    p = np.zeros(9)
    assert s.reading(0, p) is None
    p[3] = RIG.p_max_kpa[3] + 4.9
    assert s.reading(1, p) is None  # within the margin
    p[3] = RIG.p_max_kpa[3] + 5.1
    trip = s.reading(2, p)
    assert trip is not None and trip.channel == "F4" and "over-pressure" in trip.reason
    p = np.zeros(9)
    p[7] = RIG.p_min_kpa[7] - 6
    trip = s.reading(3, p)
    assert trip.channel == "P2" and "under-pressure" in trip.reason


def test_sensor_timeout_counts_from_the_last_valid_reading():
    s = SafetyMonitor(RIG, sensor_timeout_s=0.2)
    assert s.reading(0, np.zeros(9)) is None
    assert s.reading(150_000_000, None) is None
    bad = np.zeros(9)
    bad[0] = np.nan
    assert s.reading(199_000_000, bad) is None
    trip = s.reading(201_000_000, None)
    assert trip is not None and "sensor timeout" in trip.reason


def test_pass_through_outputs_the_setpoint():
    c = ChannelController(tuple(ChannelControl() for _ in range(9)), RIG.p_min_kpa, RIG.p_max_kpa)
    sp = np.linspace(-50, 140, 9)
    np.testing.assert_allclose(c.update(sp, np.zeros(9), 0.01), sp)


def test_pid_closes_the_loop_on_a_lagging_plant():
    ctl = tuple(ChannelControl(mode="pid", kp=0.5, ki=4.0) for _ in range(9))
    c = ChannelController(ctl, RIG.p_min_kpa, RIG.p_max_kpa)
    p = np.zeros(9)
    sp = np.full(9, 60.0)
    for _ in range(400):  # plant: pressure follows 0.8 × output with a lag (a leaky valve board)
        u = c.update(sp, p, 0.01)
        p += (0.8 * u - p) * 0.1
    np.testing.assert_allclose(p, sp, atol=0.5)  # the integrator removes the 20 % droop


def test_pid_anti_windup_limits_the_integrator():
    ctl = tuple(ChannelControl(mode="pid", kp=0.5, ki=4.0) for _ in range(9))
    c = ChannelController(ctl, RIG.p_min_kpa, RIG.p_max_kpa)
    sp = np.full(9, 140.0)
    for _ in range(2000):  # the plant cannot follow (stuck at 0): the output saturates
        u = c.update(sp, np.zeros(9), 0.01)
    np.testing.assert_allclose(u, RIG.p_max_kpa)
    # saturated the whole time: the integrator stayed frozen, so it recovers at once when the plant follows
    assert np.all(np.abs(c.integral) <= (np.array(RIG.p_max_kpa) - np.array(RIG.p_min_kpa)) / 4.0 + 1e-9)
    u = c.update(sp, np.full(9, 140.0), 0.01)
    assert np.all(u <= 150.0)
    assert np.all(np.abs(c.integral) < 30.0)


def test_pid_ignores_channels_without_a_reading():
    ctl = tuple(ChannelControl(mode="pid") for _ in range(9))
    c = ChannelController(ctl, RIG.p_min_kpa, RIG.p_max_kpa)
    p = np.zeros(9)
    p[2] = np.nan
    u = c.update(np.full(9, 50.0), p, 0.01)
    assert u[2] == 50.0 and u[0] > 50.0


def test_history_interpolates_at_the_frame_time():
    h = SampleHistory(capacity=8, max_extrapolation_s=0.05)
    for k in range(20):  # wraps the ring
        h.append(k * 10_000_000, np.full(9, float(k)), np.full(9, 2.0 * k))
    sp, p = h.at(155_000_000)
    np.testing.assert_allclose(sp, 15.5)
    np.testing.assert_allclose(p, 31.0)
    assert np.isnan(h.at(50_000_000)[0]).all()  # older than the history
    assert np.isnan(h.at(300_000_000)[1]).all()  # too far past the last sample
    np.testing.assert_allclose(h.at(200_000_000)[0], 19.0)


def test_a_frame_after_the_last_cycle_waits_for_the_next_and_is_interpolated():
    import threading

    h = SampleHistory(capacity=8)
    h.append(0, np.zeros(9), np.zeros(9))
    h.append(10_000_000, np.full(9, 1.0), np.full(9, 1.0))
    assert h.wait_covered(10_000_000, 0.0)  # already covered: no wait
    assert not h.wait_covered(15_000_000, 0.0)  # the next cycle has not come
    started = threading.Event()

    def next_cycle() -> None:  # the control loop's next cycle, from another thread
        started.wait(5)
        h.append(40_000_000, np.full(9, 4.0), np.full(9, 4.0))  # a late one: 30 ms after the last

    t = threading.Thread(target=next_cycle)
    t.start()
    started.set()
    assert h.wait_covered(25_000_000, 5.0)
    # it returned once the late cycle was in: interpolated across the gap, not held at 1.0
    np.testing.assert_allclose(h.at(25_000_000)[0], 2.5)
    t.join(5)


@pytest.mark.parametrize("fn", [np.inf, -np.inf])
def test_nonfinite_reading_is_not_valid(fn):
    s = SafetyMonitor(RIG, sensor_timeout_s=0.1)
    s.reading(0, np.zeros(9))
    p = np.zeros(9)
    p[0] = fn
    assert s.reading(50_000_000, p) is None
    assert s.reading(101_000_000, p) is not None


def test_loop_timing_worst_gap_counts_only_the_trial():
    from controller.timing import LoopTiming

    t = LoopTiming()
    t.started(0, 0, in_trial=False)
    t.started(900_000_000, 0, in_trial=False)  # a long gap before the trial: not this trial's
    for k in range(5):
        t.started(1_000_000_000 + k * 10_000_000, 0, in_trial=True)
    t.started(1_040_000_000 + 37_000_000, 27_000_000, in_trial=True)
    s = t.lateness_stats()
    assert s["worst_gap_ms"] == pytest.approx(37.0)
    assert s["late_cycles"] == 1 and s["within_1ms"] == pytest.approx(5 / 6)
    t.reset()
    assert t.lateness_stats()["worst_gap_ms"] is None
