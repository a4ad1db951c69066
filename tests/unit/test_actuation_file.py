"""actuators.toml: written, read back to the same laws; every problem of a bad file named at once."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from actuation import (
    ActuationError,
    Branch,
    FitStats,
    SaturatingBacklashLaw,
    load_actuators,
    nominal_laws,
    read_actuators,
    write_actuators,
)
from tests.unit.test_fuzz_files import _SETTINGS, _check, mutated

DATE = "2026-12-17T11:30:00+00:00"


def fits_for(laws: dict) -> dict[str, FitStats]:
    return {c: FitStats(0.4, (-20.0, 75.0), 300, 0.02, 7) for c in laws}


def test_the_nominal_laws_round_trip(tmp_path: Path) -> None:
    laws = nominal_laws()
    out = write_actuators(
        tmp_path / "actuators.toml", laws, run="runs/2026-12-17_id", date=DATE, fits=fits_for(laws)
    )
    back = load_actuators(out)
    assert list(back) == list(laws)
    assert back == laws  # frozen dataclasses: every parameter, the range and the lag equal
    recs = read_actuators(out)
    assert recs["F2"].stats == FitStats(0.4, (-20.0, 75.0), 300, 0.02, 7), "outliers too"
    assert recs["F2"].run == "runs/2026-12-17_id" and recs["F2"].date == DATE
    assert not (tmp_path / "actuators.toml.tmp").exists()


@settings(max_examples=30, deadline=None)
@given(
    gain=st.floats(1.0, 120.0),
    ref=st.floats(5.0, 300.0),
    half=st.floats(0.0, 10.0),
    lag=st.floats(0.0, 1.0),
    run=st.text(min_size=0, max_size=20),
)
def test_any_law_and_run_name_round_trip(tmp_path_factory, gain, ref, half, lag, run) -> None:
    law = SaturatingBacklashLaw("F3", gain, ref, gain / 3, ref / 2, half, lag, (-50.0, 140.0))
    path = tmp_path_factory.mktemp("a") / "actuators.toml"
    write_actuators(path, {"F3": law}, run=run, date=DATE, fits={"F3": FitStats(0.1, (-1.0, 2.0), 3)})
    rec = read_actuators(path)["F3"]
    assert rec.law == law and rec.run == run
    assert rec.law.theta_deg(70.0, Branch.LOADING) == law.theta_deg(70.0, Branch.LOADING)


GOOD = """format = 1
[channels.F1]
gain_pos_deg = 80.0
ref_pos_kpa = 150.0
gain_neg_deg = 27.0
ref_neg_kpa = 60.0
hysteresis_deg = 5.0
lag_s = 0.03
range_kpa = [-60.0, 150.0]
range_deg = [-25.0, 79.0]
residual_rms_deg = 0.4
date = "2026-12-17T11:30:00+00:00"
run = "runs/x"
"""


def test_a_hand_written_file_reads(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text(GOOD, encoding="utf-8")
    law = load_actuators(tmp_path / "a.toml")["F1"]
    assert law.hysteresis_deg == 5.0 and law.range_kpa == (-60.0, 150.0)
    assert law.theta_deg(150.0, Branch.UNLOADING) == pytest.approx(82.5)


def test_every_problem_is_named_with_its_line_at_once(tmp_path: Path) -> None:
    bad = (
        GOOD.replace("ref_pos_kpa = 150.0", "ref_pos_kpa = -1.0")
        .replace("range_kpa = [-60.0, 150.0]", "range_kpa = [150.0, -60.0]")
        .replace('date = "2026-12-17T11:30:00+00:00"', 'date = "yesterday"')
        + "[channels.F9]\ngain_pos_deg = 1.0\n"
    )
    (tmp_path / "a.toml").write_text(bad, encoding="utf-8")
    with pytest.raises(ActuationError) as info:
        load_actuators(tmp_path / "a.toml")
    text = str(info.value)
    assert f"{tmp_path / 'a.toml'}:4: channels.F1.ref_pos_kpa: must be positive" in text
    assert ":12: channels.F1.date: date must be an ISO 8601" in text
    assert ":14: channels.F9: unknown channel F9" in text
    assert info.value.exit_code == 2


def test_the_checks_between_keys(tmp_path: Path) -> None:
    bad = GOOD.replace("range_kpa = [-60.0, 150.0]", "range_kpa = [150.0, -60.0]")
    (tmp_path / "a.toml").write_text(bad, encoding="utf-8")
    with pytest.raises(
        ActuationError, match=r":9: channels\.F1\.range_kpa: range_kpa = \[150\.0, -60\.0\] must be"
    ):
        load_actuators(tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text("format = 1\n[channels]\n", encoding="utf-8")
    with pytest.raises(ActuationError, match="no channel; give at least one"):
        load_actuators(tmp_path / "b.toml")


def test_missing_unreadable_and_wrong_files(tmp_path: Path) -> None:
    with pytest.raises(ActuationError, match="actuators file not found; `softhand identify --out"):
        load_actuators(tmp_path / "none.toml")
    (tmp_path / "bin.toml").write_bytes(b"\0\1\2")
    with pytest.raises(ActuationError, match=r"bin\.toml"):
        load_actuators(tmp_path / "bin.toml")
    (tmp_path / "syntax.toml").write_text("format = \n", encoding="utf-8")
    with pytest.raises(ActuationError, match=r"syntax\.toml"):
        load_actuators(tmp_path / "syntax.toml")
    (tmp_path / "rig.toml").write_text('[transport]\nkind = "modbus-tcp"\n', encoding="utf-8")
    with pytest.raises(ActuationError, match=r"transport: unknown key transport"):
        load_actuators(tmp_path / "rig.toml")


def test_writing_refuses_what_it_could_not_read_back(tmp_path: Path) -> None:
    laws = nominal_laws()
    with pytest.raises(ActuationError, match="no fit statistics for F1"):
        write_actuators(tmp_path / "a.toml", {"F1": laws["F1"]}, run="r", date=DATE, fits={})
    nan = FitStats(float("nan"), (0.0, 1.0))
    with pytest.raises(ActuationError, match="non-finite"):
        write_actuators(tmp_path / "a.toml", {"F1": laws["F1"]}, run="r", date=DATE, fits={"F1": nan})
    assert not (tmp_path / "a.toml").exists()


def _nominal_file() -> bytes:
    import tempfile

    laws = nominal_laws()
    with tempfile.TemporaryDirectory() as d:
        return write_actuators(
            Path(d) / "a.toml", laws, run="runs/x", date=DATE, fits=fits_for(laws)
        ).read_bytes()


@_SETTINGS
@given(data=mutated(_nominal_file()))
def test_a_mutated_file_loads_or_is_refused_in_one_line_naming_it(tmp_path_factory, data) -> None:
    _check(tmp_path_factory.mktemp("fuzz"), "actuators.toml", data, load_actuators, ActuationError)
