"""The picker's trial list: every example trial loads and plans; broken ones carry their error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hal
from tui.trials import TrialEntry, check_limits, scan_trials

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def rig():
    return hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")


def test_the_example_trials_all_plan_with_durations_and_profiles(rig) -> None:
    entries = scan_trials(ROOT / "examples" / "trials", rig)
    assert entries, "examples/trials holds trial files"
    for e in entries:
        assert e.ok, f"{e.path.name}: {e.error}"
        assert e.duration_s and e.duration_s > 0
        profile = e.profile("F1", points=50)
        assert len(profile) == 50
        assert max(abs(v) for v in profile) > 0 or e.name == "release"


def test_broken_files_are_kept_with_an_error_that_names_the_place(rig, tmp_path: Path) -> None:
    (tmp_path / "a_syntax.toml").write_text("[trial\nname = 'x'\n")
    (tmp_path / "b_over.toml").write_text(
        '[trial]\nname = "over"\n\n[[steps]]\nkind = "set"\npressures_kpa = { F2 = 400 }\nramp_s = 1.0\n'
    )
    (tmp_path / "c_kind.toml").write_text('[trial]\nname = "k"\n\n[[steps]]\nkind = "rmap"\n')
    (tmp_path / "notes.txt").write_text("not a trial")
    entries = {e.path.name: e for e in scan_trials(tmp_path, rig)}
    assert sorted(entries) == ["a_syntax.toml", "b_over.toml", "c_kind.toml"]
    for e in entries.values():
        assert not e.ok and e.timeline is None and e.profile("F1") == []
    assert "a_syntax.toml" in entries["a_syntax.toml"].error
    assert "F2" in entries["b_over.toml"].error and "400" in entries["b_over.toml"].error
    assert "rmap" in entries["c_kind.toml"].error


def test_check_limits_names_channel_value_and_time(rig) -> None:
    class Plan:
        times_s = np.array([0.0, 1.0, 2.0])
        kpa = np.zeros((3, 9))

    assert check_limits(Plan, rig) is None
    Plan.kpa = np.zeros((3, 9))
    Plan.kpa[2, 8] = -70.0
    assert check_limits(Plan, rig) == "P3 would be -70 kPa at t = 2 s, below p_min_kpa -60 of the rig"


def test_an_entry_without_a_plan_has_no_duration() -> None:
    e = TrialEntry(Path("x.toml"), "x", "", error="bad")
    assert e.duration_s is None and not e.ok
