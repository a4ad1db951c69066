"""trial.toml: the examples load; bad files fail with file, line and step, before anything connects."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hal
from controller import TrialError, load_trial, parse_trial, plan_timeline
from controller.program import compile_program

ROOT = Path(__file__).resolve().parents[2]
RIG = hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")
EXAMPLES = sorted((ROOT / "examples" / "trials").glob("*.toml"))

GOOD = """\
[trial]
name = "t"

[[steps]]
kind = "mark"
name = "grasp"

[[steps]]
kind = "ramp"
pressures_kpa = { F1 = 50, F3 = -20 }
duration_s = 1.0

[[steps]]
kind = "hold"
duration_s = 0.5
"""


def test_examples_load_and_plan():
    names = {p.stem for p in EXAMPLES}
    assert {"single_direction_grasp", "bidirectional_grasp", "pressure_sweep", "release"} <= names
    for path in EXAMPLES:
        trial = load_trial(path, RIG)
        timeline = plan_timeline(trial, RIG)
        assert timeline.total_s > 0
        assert timeline.kpa.shape == (len(timeline.times_s), 9)


def test_bidirectional_example_has_the_stages_and_suction():
    trial = load_trial(ROOT / "examples/trials/bidirectional_grasp.toml", RIG)
    marks = [s.name for s in trial.walk() if s.kind == "mark"]
    assert marks == ["rest", "grasp", "hold", "bidirectional", "release"]
    timeline = plan_timeline(trial, RIG)
    assert timeline.kpa[:, 2].min() < 0 and timeline.kpa[:, 3].min() < 0  # F3, F4 bend outward
    assert timeline.kpa[-1].tolist() == [0.0] * 9


def test_repeat_unrolls_with_labels():
    text = (
        GOOD
        + '\n[[steps]]\nkind = "repeat"\ncount = 3\n  [[steps.steps]]\n  kind = "hold"\n  duration_s = 0.1\n'
    )
    trial = parse_trial(text, "x.toml", RIG)
    actions = compile_program(trial)
    assert [a.step.label for a in actions[-3:]] == ["4.1", "4.1", "4.1"]
    assert [a.iteration for a in actions[-3:]] == [(0,), (1,), (2,)]
    assert plan_timeline(trial, RIG).total_s == pytest.approx(1.5 + 0.3)


def test_instant_set_is_planned_at_the_slew_limit():
    text = '[trial]\nname = "t"\n[[steps]]\nkind = "set"\npressures_kpa = { F1 = 120 }\n'
    timeline = plan_timeline(parse_trial(text, "x.toml"), RIG)
    assert timeline.total_s == pytest.approx(120 / RIG.channel("F1").max_slew_kpa_s)


@pytest.mark.parametrize(
    ("old", "new", "line", "words"),
    [
        ("F1 = 50", "F7 = 50", 10, ["unknown channel", "F7", "step 2 (ramp)"]),
        ("F1 = 50", "F1 = 500", 10, ["outside the rig's limits", "step 2 (ramp)", "F1"]),
        ("duration_s = 0.5", "duration_s = -0.5", 15, ["negative", "step 3 (hold)"]),
        ('kind = "hold"', 'kind = "hover"', 14, ["unknown step kind", "hover", "step 3"]),
        ("duration_s = 0.5", 'duration_s = "long"', 15, ["finite number", "step 3 (hold)"]),
        ("duration_s = 1.0", "duration_s = 0.01", 11, ["slew limit", "step 2 (ramp)"]),
        ('name = "grasp"', "name = 3", 6, ["stage name", "step 1 (mark)"]),
    ],
)
def test_errors_name_file_line_and_step(old, new, line, words):
    with pytest.raises(TrialError) as info:
        parse_trial(GOOD.replace(old, new, 1), "bad.toml", RIG)
    msg = str(info.value)
    assert msg.startswith(f"bad.toml:{line}:"), msg
    for w in words:
        assert w in msg, msg
    assert info.value.exit_code == 2


def test_toml_syntax_error_has_the_line():
    with pytest.raises(TrialError, match=r"^bad.toml:3: not valid TOML"):
        parse_trial('[trial]\nname = "t"\nkind = = 3\n', "bad.toml")


def test_wait_conditions():
    base = '[trial]\nname = "t"\n[[steps]]\nkind = "wait"\nuntil = "{}"\ntimeout_s = 1\n'
    trial = parse_trial(base.format("F3_theta_deg <= -20"), "w.toml", RIG)
    cond = trial.steps[0].condition
    assert cond.holds(-25) and not cond.holds(-10) and not cond.holds(float("nan"))
    with pytest.raises(TrialError, match="unknown signal"):
        parse_trial(base.format("F9_theta_deg <= -20"), "w.toml")
    with pytest.raises(TrialError, match="SIGNAL OP VALUE"):
        parse_trial(base.format("F3_theta_deg is small"), "w.toml")


def test_missing_file_names_it(tmp_path):
    with pytest.raises(TrialError, match=r"nope\.toml: cannot read"):
        load_trial(tmp_path / "nope.toml")


# -- a stream of bad trial files ------------------------------------------------------------------

_MUTATIONS = [
    (
        "F1 = 50",
        st.sampled_from(["F0 = 50", "X1 = 50", "f1 = 50", "F1 = 151", "F1 = -61", 'F1 = "50"', "F1 = nan"]),
    ),
    (
        "duration_s = 0.5",
        st.sampled_from(["duration_s = -1", 'duration_s = "1"', "duration_s = inf", "duration_s = true"]),
    ),
    (
        'kind = "hold"',
        st.text(alphabet="abcdefghxyz", min_size=1, max_size=8).map(lambda s: f'kind = "{s}z"'),
    ),
    ('name = "t"', st.sampled_from(["name = 1", 'name = ""', "name = []"])),
    ("duration_s = 1.0", st.sampled_from(["duration_s = 0.001", "duration_s = -2.0", "ramp_s = 1.0"])),
    ('kind = "mark"', st.sampled_from(['kind = "marks"', "kind = 1", 'knd = "mark"'])),
    ("[[steps]]", st.sampled_from(["[[step]]", "[steps]", "[[steps]"])),
]


@st.composite
def bad_trials(draw) -> str:
    k = draw(st.integers(0, len(_MUTATIONS) - 1))
    old, replacement = _MUTATIONS[k]
    occurrence = draw(st.integers(0, max(0, GOOD.count(old) - 1)))
    parts = GOOD.split(old)
    text = old.join(parts[: occurrence + 1]) + draw(replacement) + old.join(parts[occurrence + 1 :])
    return text


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(bad_trials())
def test_bad_trial_stream_always_gives_a_trial_error_with_a_location(text):
    with pytest.raises(TrialError) as info:
        parse_trial(text, "gen.toml", RIG)
    msg = str(info.value)
    assert msg.startswith("gen.toml")
    assert info.value.line is not None or "[[steps]]" in msg or "[trial]" in msg, msg
    assert info.value.exit_code == 2
