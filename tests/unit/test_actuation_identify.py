"""The identification fit recovers a known law from noisy samples; the sweep stays inside the rig's limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from actuation import ActuationError, Branch, nominal_laws
from actuation.identify import (
    MIN_VIEWS,
    ChannelSweep,
    fit_channel,
    lagged,
    partner_channels,
    play,
    seen_enough,
    sensitivity,
    simulate,
)
from actuation.law import SaturatingBacklashLaw
from actuation.sweep import GROUPS, MIN_SPAN_KPA, ChannelLimits, plan_sweep
from kinematics.names import CHANNELS

SIM_LIMITS = ChannelLimits(-60.0, 150.0, 600.0)


def sweep_history(
    channel: str, limits: ChannelLimits = SIM_LIMITS, dt: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """The planned sweep's setpoints for ``channel`` on a 100 Hz grid (s, kPa)."""
    plan = plan_sweep({channel: limits}, [channel])
    t, p, now, level = [0.0], [0.0], 0.0, 0.0
    for s in plan.steps:
        if s.kind == "mark":
            continue
        n = max(1, round(s.duration_s / dt))
        goal = s.pressures_kpa[channel] if s.pressures_kpa else level
        for k in range(1, n + 1):
            t.append(now + k * dt)
            p.append(level + (goal - level) * k / n)
        now, level = now + n * dt, goal
    return np.asarray(t), np.asarray(p)


def synthetic(
    true: SaturatingBacklashLaw, noise_deg: float, seed: int = 0, fps: float = 30.0, delay_s: float = 0.0
) -> ChannelSweep:
    rng = np.random.default_rng(seed)
    t, p = sweep_history(true.channel)
    theta = simulate(true, t, p)
    ft = np.arange(0.0, t[-1], 1.0 / fps) + rng.uniform(0, 0.01)
    angle = np.interp(ft - delay_s, t, theta) + rng.normal(0.0, noise_deg, ft.size)
    angle[rng.random(ft.size) < 0.05] = np.nan  # frames the reconstruction failed
    measured = p + rng.normal(0.0, 0.15, p.size)
    return ChannelSweep(true.channel, t, measured, ft, angle)


def test_play_holds_on_a_reversal_until_the_width_is_taken_up() -> None:
    out = play(np.array([0.0, 3.0, 6.0, 5.0, 3.0, 1.0, 0.0]), 1.5)
    assert out.tolist() == [0.0, 1.5, 4.5, 4.5, 4.5, 2.5, 1.5]


def _play_reference(curve: list[float], h: float) -> list[float]:
    out, y = [], curve[0]
    for f in curve:
        y = min(max(y, f - h), f + h)
        out.append(y)
    return out


def _lag_reference(t: list[float], x: list[float], tau: float) -> list[float]:
    out, y, last = [], x[0], t[0]
    for tk, xk in zip(t, x, strict=True):
        y += (1.0 - math.exp(-(tk - last) / tau)) * (xk - y)
        last = tk
        out.append(y)
    return out


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-90, 90), min_size=1, max_size=60),
    st.floats(0.0, 10.0),
    st.floats(0.001, 1.0),
    st.integers(0, 2**31),
)
def test_the_compiled_play_and_lag_are_the_plain_recurrences(curve, h, tau, seed) -> None:
    t = np.cumsum(np.random.default_rng(seed).uniform(0.005, 0.02, len(curve)))
    x = np.array(curve)
    assert play(x, h).tolist() == pytest.approx(_play_reference(curve, h), abs=1e-12)
    assert lagged(t, x, tau).tolist() == pytest.approx(_lag_reference(t.tolist(), curve, tau), abs=1e-9)
    assert lagged(t, x, 0.0).tolist() == curve


@pytest.mark.parametrize("gain", [0.8, 1.0, 1.2])
def test_the_fit_recovers_a_known_law_from_noisy_samples(gain: float) -> None:
    nominal = nominal_laws()["F2"]
    true = SaturatingBacklashLaw(
        "F2",
        nominal.gain_pos_deg * 0.97,
        150.0 / gain,
        nominal.gain_neg_deg * 1.05,
        60.0 / gain,
        1.9,
        0.045,
        (-57.0, 142.5),
    )
    fit = fit_channel(synthetic(true, noise_deg=0.4, delay_s=0.08), nominal)
    law = fit.law
    assert law.hysteresis_deg == pytest.approx(true.hysteresis_deg, abs=0.25)
    assert law.lag_s == pytest.approx(true.lag_s, abs=0.01), "the lag apart from the camera's delay"
    assert fit.stats.camera_delay_s == pytest.approx(0.08, abs=0.01)
    assert sensitivity(law, nominal) == pytest.approx(sensitivity(true, nominal), rel=0.03)
    grid = np.linspace(-55.0, 140.0, 40)
    for branch in Branch:
        err = [law.theta_deg(x, branch) - true.theta_deg(x, branch) for x in grid]
        assert np.max(np.abs(err)) < 0.6
    assert 0.3 < fit.stats.residual_rms_deg < 0.5, "the residual is the noise, no more"
    assert fit.stats.samples == int(fit.used.sum())


def _f2_law(gain: float = 1.0) -> SaturatingBacklashLaw:
    nominal = nominal_laws()["F2"]
    return SaturatingBacklashLaw(
        "F2", nominal.gain_pos_deg, 150.0 / gain, nominal.gain_neg_deg, 60.0 / gain, 2.5, 0.03, (-57.0, 142.5)
    )


def test_frames_the_reconstruction_got_grossly_wrong_are_left_out() -> None:
    # the simulated camera's mirrored pose: a few frames 18° off, nothing in the frame flags them
    true, nominal = _f2_law(1.15), nominal_laws()["F2"]
    data = synthetic(true, noise_deg=0.3, seed=2)
    rng = np.random.default_rng(5)
    wrong = np.isfinite(data.angle_deg) & (rng.random(data.angle_deg.size) < 0.03)
    angle = np.where(wrong, data.angle_deg + 18.0, data.angle_deg)
    fit = fit_channel(ChannelSweep("F2", data.time_s, data.pressure_kpa, data.frame_time_s, angle), nominal)
    # at soft-L1's fixed 1° scale and with every frame in the residual: RMS ~3°, width 0.6° off
    assert fit.stats.residual_rms_deg < 0.4, "the residual is the scatter of the frames kept"
    assert fit.stats.outliers == int(wrong.sum()) and not fit.used[wrong].any()
    assert fit.law.hysteresis_deg == pytest.approx(true.hysteresis_deg, abs=0.25)
    assert sensitivity(fit.law, nominal) == pytest.approx(sensitivity(true, nominal), rel=0.03)


def test_with_few_frames_the_outliers_stay_rather_than_refuse_the_channel() -> None:
    # a starved online camera: 36 frames over the sweep, 8 of them far off; leaving them out would leave
    # fewer than MIN_FRAMES, so the channel is fitted on all of them (as before the outlier passes)
    true, nominal = _f2_law(), nominal_laws()["F2"]
    data = synthetic(true, noise_deg=0.3, fps=36.0 / sweep_history("F2")[0][-1])
    angle = np.nan_to_num(data.angle_deg, nan=0.0)
    angle[::5] += 15.0
    fit = fit_channel(ChannelSweep("F2", data.time_s, data.pressure_kpa, data.frame_time_s, angle), nominal)
    assert fit.stats.outliers == 0 and fit.stats.samples == int(np.isfinite(angle).sum())


def _shared_error(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A split error between a channel and its partner (degrees of the channel's angle) as the simulated
    camera's: it depends on the whole hand's pose, not on the channel's angle alone (a function of that
    alone would be the law's to the fit, and no partner could tell it apart)."""
    return 0.04 * theta + 1.5 * np.sin(2 * np.pi * t / 5.0)


def _with_partner(true: SaturatingBacklashLaw, seed: int = 0) -> tuple[ChannelSweep, np.ndarray]:
    """F2's sweep with the shared error in its θ and, seen from the other side (a third of it, the other
    sign), in its palm actuator's angle, which rests at 0 kPa; and the true θ at the frames."""
    rng = np.random.default_rng(seed)
    t, p = sweep_history(true.channel)
    ft = np.arange(0.0, t[-1], 1.0 / 30.0)
    theta = np.interp(ft, t, simulate(true, t, p))
    err = _shared_error(theta, ft)
    angle = theta + err + rng.normal(0.0, 0.1, ft.size)
    palm = 0.4 - err / 3.0 + rng.normal(0.0, 0.03, ft.size)
    palm_kpa = rng.normal(0.0, 0.15, ft.size)
    measured = p + rng.normal(0.0, 0.15, p.size)
    return ChannelSweep(true.channel, t, measured, ft, angle, ((palm, palm_kpa),)), theta


def test_the_error_a_channel_shares_with_its_resting_partner_is_taken_out() -> None:
    true, nominal = _f2_law(), nominal_laws()["F2"]
    data, theta = _with_partner(true)
    alone = fit_channel(
        ChannelSweep("F2", data.time_s, data.pressure_kpa, data.frame_time_s, data.angle_deg), nominal
    )
    fit = fit_channel(data, nominal)
    assert fit.partner_gain == pytest.approx(-3.0, abs=0.3)
    assert fit.stats.residual_rms_deg < 0.2
    assert abs(fit.law.hysteresis_deg - true.hysteresis_deg) < 0.25
    law_err = np.sqrt(np.mean((fit.predicted_deg[fit.used] - theta[fit.used]) ** 2))
    alone_err = np.sqrt(np.mean((alone.predicted_deg[alone.used] - theta[alone.used]) ** 2))
    assert law_err < 0.2, "the law is the plant's, not the camera's"
    # without the partner the camera's error is the fit's: a residual near the 1° and a law 2° off
    assert alone.stats.residual_rms_deg > 0.9 and alone_err > 1.0
    np.testing.assert_allclose(data.angle_deg - fit.shared_deg - fit.predicted_deg, 0, atol=0.6)


def test_a_partner_that_moves_is_not_a_reference() -> None:
    true, nominal = _f2_law(), nominal_laws()["F2"]
    data, _ = _with_partner(true)
    ((palm, _kpa),) = data.partners
    # its own pressure moving (a trial, not the sweep): at any one pressure its angle still differs by its
    # own hysteresis, which is no error of the camera's
    ramp = np.where(np.arange(palm.size) % 3 == 0, 0.0, 80.0)
    moving = ChannelSweep(
        "F2", data.time_s, data.pressure_kpa, data.frame_time_s, data.angle_deg, ((palm, ramp),)
    )
    fit = fit_channel(moving, nominal)
    assert fit.partner_gain == 0.0 and not np.any(fit.shared_deg)


def test_partners_and_views() -> None:
    assert partner_channels("F1") == ("P2",) and partner_channels("F5") == ("P1",)
    assert partner_channels("P2") == ("F1", "F2", "F3", "F4") and partner_channels("P3") == ("F6",)
    out = seen_enough(np.array([1.0, 2.0, 3.0, 4.0]), np.array([MIN_VIEWS - 1, MIN_VIEWS, np.nan, 5]))
    np.testing.assert_array_equal(out, [np.nan, 2.0, 3.0, 4.0])  # an unknown count keeps the angle
    np.testing.assert_array_equal(seen_enough(np.array([1.0]), None), [1.0])


def test_a_sweep_without_suction_fits_the_inward_side_only() -> None:
    nominal = nominal_laws()["F1"]
    limits = ChannelLimits(0.0, 120.0, 300.0)
    t, p = sweep_history("F1", limits)
    assert p.min() == 0.0
    ft = np.arange(0.0, t[-1], 1 / 30)
    data = ChannelSweep("F1", t, p, ft, np.interp(ft, t, simulate(nominal, t, p)))
    law = fit_channel(data, nominal).law
    assert law.gain_neg_deg == 0.0 and law.range_kpa[0] == 0.0


def test_too_few_frames_or_no_sweep_are_refused() -> None:
    nominal = nominal_laws()["F1"]
    t = np.linspace(0, 5, 500)
    with pytest.raises(ActuationError, match="only 3 camera frames"):
        fit_channel(ChannelSweep("F1", t, t * 20, np.array([1.0, 2.0, 3.0]), np.ones(3)), nominal)
    with pytest.raises(ActuationError, match="the pressure hardly moved"):
        fit_channel(ChannelSweep("F1", t, t * 0, t, t * 0), nominal)


limits = st.builds(
    ChannelLimits,
    p_min_kpa=st.floats(-100.0, 0.0),
    p_max_kpa=st.floats(MIN_SPAN_KPA + 1.5, 400.0),
    max_slew_kpa_s=st.floats(5.0, 2000.0),
)


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.sampled_from(CHANNELS), limits, min_size=1))
def test_the_sweep_stays_inside_the_limits_and_slew(table: dict[str, ChannelLimits]) -> None:
    plan = plan_sweep(table, table)
    assert set(plan.channels) == set(table)
    level = dict.fromkeys(table, 0.0)
    seen_top, seen_bottom = set(), set()
    for s in plan.steps:
        if s.kind != "ramp":
            continue
        for c, v in s.pressures_kpa.items():
            lim = table[c]
            assert lim.p_min_kpa <= v <= lim.p_max_kpa
            assert abs(v - level[c]) / s.duration_s <= lim.max_slew_kpa_s + 1e-6
            seen_top |= {c} if v == plan.span_kpa[c][1] else set()
            seen_bottom |= {c} if v == plan.span_kpa[c][0] else set()
            level[c] = v
    assert all(v == 0.0 for v in level.values()), "the sweep ends at 0 kPa"
    assert seen_top == set(table) and seen_bottom == set(table), "both ends of every range"
    # one group at a time: no ramp moves channels of two groups
    for s in plan.steps:
        if s.kind == "ramp":
            assert sum(1 for g in GROUPS if set(g) & set(s.pressures_kpa)) == 1


def test_the_whole_hand_sweeps_in_about_a_minute_on_the_simulated_rig() -> None:
    plan = plan_sweep(dict.fromkeys(CHANNELS, SIM_LIMITS))
    assert plan.total_s <= 65.0  # five groups of some 12 s (actuation/sweep.py)


@pytest.mark.parametrize(
    ("lim", "match"),
    [
        (ChannelLimits(-60.0, 10.0, 600.0), r"channels\.F2: p_max_kpa = 10 leaves no room"),
        (ChannelLimits(10.0, 150.0, 600.0), r"channels\.F2: limits \[10, 150\] kPa do not contain 0 kPa"),
    ],
)
def test_limits_without_room_are_refused(lim: ChannelLimits, match: str) -> None:
    with pytest.raises(ActuationError, match=match):
        plan_sweep({"F2": lim, "F1": SIM_LIMITS}, ["F1", "F2"])


def test_the_sweep_is_a_trial_the_controller_accepts_on_the_simulated_rig() -> None:
    import hal
    from controller.trial_file import parse_trial
    from sim.process import ROOT

    rig = hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")
    lim = {c.name: ChannelLimits(c.p_min_kpa, c.p_max_kpa, c.max_slew_kpa_s) for c in rig.channels}
    plan = plan_sweep(lim)
    trial = parse_trial(plan.trial_toml(), "sweep.toml", rig)  # limits and slew checked as for any trial
    assert trial.name == "identification sweep"
    assert sum(1 for s in plan.steps if s.kind == "mark") == len(GROUPS)


def test_a_partner_seen_in_too_few_frames_costs_no_frames() -> None:
    # the palm's reconstruction failed on most frames: the channel is fitted on all of its own, uncorrected
    true, nominal = _f2_law(), nominal_laws()["F2"]
    data, _ = _with_partner(true)
    ((palm, kpa),) = data.partners
    sparse = np.where(np.arange(palm.size) % 20 == 0, palm, np.nan)
    fit = fit_channel(
        ChannelSweep(
            "F2", data.time_s, data.pressure_kpa, data.frame_time_s, data.angle_deg, ((sparse, kpa),)
        ),
        nominal,
    )
    assert fit.partner_gain == 0.0 and fit.stats.samples + fit.stats.outliers == int(
        np.isfinite(data.angle_deg).sum()
    )
