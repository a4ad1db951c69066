"""Angle steps in trial.toml: parsed, checked against each finger's reachable range, played as angle
targets, planned in the timeline; rig.toml's pose_hold_s / pose_fault_s."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hal
from actuation import Branch, nominal_laws
from controller import TrialError, parse_trial, plan_timeline
from controller.player import ProgramPlayer
from controller.program import compile_program
from controller.timeline import format_timeline
from controller.trial import reachable_deg
from hal.errors import RigConfigError

ROOT = Path(__file__).resolve().parents[2]
RIG = hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")

TRIAL = """\
[trial]
name = "angles"
[[steps]]
kind = "angle"
angles_deg = {{ F2 = {deg} }}
ramp_s = 1.0
[[steps]]
kind = "hold"
duration_s = 1.0
[[steps]]
kind = "set"
pressures_kpa = {{ F2 = 0 }}
"""


def test_an_angle_step_is_parsed_with_its_ramp_and_described():
    t = parse_trial(TRIAL.format(deg=40), "t.toml", RIG)
    step = t.steps[0]
    assert step.kind == "angle" and step.angles_deg == {"F2": 40.0} and step.duration_s == 1.0
    assert step.describe() == "angle F2 40° over 1 s"
    same = parse_trial(TRIAL.format(deg=40).replace("ramp_s", "duration_s"), "t.toml", RIG)
    assert same.steps[0].duration_s == 1.0


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (("F2 = 40", "P1 = 10"), "angles_deg.P1: unknown finger"),
        (("ramp_s = 1.0", "ramp_s = 1.0\nduration_s = 1.0"), "give ramp_s or duration_s"),
        (("F2 = 40", ""), "angles_deg must be a non-empty table"),
    ],
)
def test_bad_angle_steps_are_refused_naming_the_step(change, needle):
    text = TRIAL.format(deg=40).replace(*change)
    with pytest.raises(TrialError) as err:
        parse_trial(text, "t.toml", RIG)
    assert "t.toml:" in str(err.value) and "step 1" in str(err.value) and needle in str(err.value)


def test_an_unreachable_angle_is_refused_with_the_range_and_why():
    lo, hi, _ = reachable_deg("F2", RIG)
    law = nominal_laws()["F2"]
    assert hi == pytest.approx(min(110.0, law.theta_deg(150.0, Branch.LOADING)))
    assert lo == pytest.approx(max(-60.0, law.theta_deg(-60.0, Branch.UNLOADING)))
    with pytest.raises(TrialError) as err:
        parse_trial(TRIAL.format(deg=round(hi + 1)), "t.toml", RIG)
    text = str(err.value)
    assert text.startswith("t.toml:5: step 1 (angle): angles_deg.F2 = ")
    assert f"[{lo:.1f}, {hi:.1f}]°" in text and "channels.F2" in text
    # inside the range: accepted
    parse_trial(TRIAL.format(deg=round(hi - 1)), "t.toml", RIG)


def test_the_reachable_range_follows_the_laws_given():
    weak = {**nominal_laws(), "F2": nominal_laws(reach=0.5)["F2"]}
    _, hi_weak, _ = reachable_deg("F2", RIG, weak)
    _, hi, _ = reachable_deg("F2", RIG)
    assert hi_weak < hi - 20
    with pytest.raises(TrialError):
        parse_trial(TRIAL.format(deg=round(hi_weak + 2)), "t.toml", RIG, weak)


def test_the_player_ramps_the_angle_target_and_a_set_hands_it_back():
    t = parse_trial(TRIAL.format(deg=40), "t.toml", RIG)
    player = ProgramPlayer(compile_program(t))
    player.step(0.0, np.zeros(9), {"F2_theta_deg": 10.0})
    assert player.angle_target[1] == pytest.approx(10.0)  # from the latest reconstructed θ
    player.step(0.5, np.zeros(9), {})
    assert player.angle_target[1] == pytest.approx(25.0)
    assert np.isnan(player.angle_target[[0, 2, 3, 4, 5]]).all()
    player.step(1.5, np.zeros(9), {})
    assert player.angle_target[1] == pytest.approx(40.0)
    out = player.step(3.0, np.zeros(9), {})  # the hold began at 1.5 s, when the ramp was seen done
    assert np.isnan(player.angle_target[1]) and out.done


def test_without_a_pose_the_ramp_starts_from_the_estimate():
    t = parse_trial(TRIAL.format(deg=40), "t.toml", RIG)
    player = ProgramPlayer(compile_program(t))
    player.step(0.0, np.zeros(9), {}, estimate_deg={"F2_theta_deg": -2.5})
    player.step(0.5, np.zeros(9), {})
    assert player.angle_target[1] == pytest.approx((-2.5 + 40.0) / 2)


def test_the_timeline_plans_angle_targets_and_the_feed_forward():
    t = parse_trial(TRIAL.format(deg=40), "t.toml", RIG)
    tl = plan_timeline(t, RIG)
    assert tl.angles_deg is not None and tl.angles_deg.shape == (len(tl.times_s), 6)
    assert np.nanmax(tl.angles_deg[:, 1]) == 40.0
    ff = nominal_laws()["F2"].pressure_kpa(40.0, Branch.LOADING)
    assert tl.kpa[:, 1].max() == pytest.approx(ff)
    text = format_timeline(tl, t)
    assert "angle targets per finger" in text and "F2: 0.00→–  1.00→40" in text


def test_rig_pose_times_are_read_and_checked():
    text = (ROOT / "examples" / "rigs" / "sim.toml").read_text()
    rig = hal.parse_rig(text.replace("control_rate_hz = 100", "control_rate_hz = 100\npose_hold_s = 0.5"))
    assert rig.pose_hold_s == 0.5 and rig.pose_fault_s == 1.5
    bad = text.replace(
        "control_rate_hz = 100", "control_rate_hz = 100\npose_hold_s = 2.0\npose_fault_s = 1.0"
    )
    with pytest.raises(RigConfigError, match=r"rig.pose_fault_s: pose_fault_s = 1 s must be longer"):
        hal.parse_rig(bad, "r.toml")
