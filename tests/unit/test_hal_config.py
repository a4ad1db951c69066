"""rig.toml loading: the example files load; bad files fail with the file, the key and the reason."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hal
from hal.config import parse_rig
from kinematics.names import CHANNELS

RIGS = Path(__file__).resolve().parents[2] / "examples" / "rigs"
SIM = (RIGS / "sim.toml").read_text()


def test_sim_toml_holds_the_default_register_map_of_the_design() -> None:
    rig = hal.load_rig(RIGS / "sim.toml")
    assert rig.transport.kind == "modbus-tcp" and rig.transport.unit == 1
    assert rig.transport.timeout_s == 0.05
    assert [c.name for c in rig.channels] == list(CHANNELS)
    assert [c.setpoint_register for c in rig.channels] == list(range(9))
    assert [c.pressure_register for c in rig.channels] == list(range(9))
    assert all(c.data_type == "int16" and c.scale == 0.1 for c in rig.channels)
    assert (rig.pump_coil, rig.vent_coil, rig.watchdog.clear_coil) == (0, 1, 2)
    assert rig.watchdog.register == 100 and rig.status.register == 100
    assert rig.p_min_kpa == [-60.0] * 9 and rig.p_max_kpa == [150.0] * 9
    assert rig.control_rate_hz == 100 and rig.sensor_timeout_s == 0.2
    assert rig.camera is not None and rig.camera.source.startswith("http://")


@pytest.mark.parametrize("name", ["rtu.toml", "board.toml"])
def test_the_other_example_rigs_load(name: str) -> None:
    rig = hal.load_rig(RIGS / name)
    assert len(rig.channels) == 9


def _bad(text: str, path: str = "bad-rig.toml") -> str:
    with pytest.raises(hal.RigConfigError) as err:
        parse_rig(text, path)
    message = str(err.value)
    assert message.startswith(f"{path}: ")
    return message


def test_unknown_channel_is_named() -> None:
    message = _bad(SIM + "\n[channels.F7]\nsetpoint_register = 20\npressure_register = 20\n")
    assert "channels.F7" in message and "unknown channel" in message


def test_overlapping_registers_are_named() -> None:
    text = SIM.replace("[channels.F2]\nsetpoint_register = 1", "[channels.F2]\nsetpoint_register = 0")
    message = _bad(text)
    assert "channels.F2.setpoint_register" in message and "overlapping" in message and "F1" in message


def test_float32_takes_two_registers_and_overlaps_its_neighbour() -> None:
    text = SIM.replace("[channels.F1]\n", '[channels.F1]\ndata_type = "float32"\n')
    message = _bad(text)
    assert "channels.F2" in message and "overlapping" in message


def test_limits_out_of_order() -> None:
    text = SIM.replace("[channels.F3]\n", "[channels.F3]\np_min_kpa = 10.0\np_max_kpa = 5.0\n")
    message = _bad(text)
    assert "channels.F3" in message and "out of order" in message


def test_missing_transport() -> None:
    text = re.sub(r"\[transport\].*?\n\n", "", SIM, flags=re.S)
    assert "[transport]" not in text
    message = _bad(text)
    assert "[transport]" in message and "missing" in message


def test_missing_channel_unknown_key_bad_type_and_toml_syntax() -> None:
    assert "P3" in _bad(SIM.replace("[channels.P3]\nsetpoint_register = 8\npressure_register = 8\n", ""))
    assert "transport.speed" in _bad(SIM.replace("unit = 1\n", "unit = 1\nspeed = 3\n"))
    assert "transport.port" in _bad(SIM.replace("port = 5020", 'port = "five"'))
    assert "not valid TOML" in _bad(SIM + "\n[[[")
    assert "limits" in _bad(
        SIM.replace('data_type = "int16"', 'data_type = "int16"\n', 1).replace("scale = 0.1", "scale = 0.001")
    )


def test_a_missing_file_says_so(tmp_path: Path) -> None:
    with pytest.raises(hal.RigConfigError, match="cannot read rig file"):
        hal.load_rig(tmp_path / "nope.toml")


_VALUES = st.one_of(
    st.integers(-70000, 70000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.booleans(),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _paths(data: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for key, value in data.items():
        out.append((*prefix, key))
        if isinstance(value, dict):
            out += _paths(value, (*prefix, key))
    return out


BASE = tomllib.loads(SIM)
PATHS = _paths(BASE)


def _dump(data: dict) -> str:
    """A tiny TOML writer for the shapes rig files have (tables of scalars, lists and inline tables)."""
    lines: list[str] = []

    def scalar(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
        if isinstance(v, str):
            return '"' + v.encode("unicode_escape").decode().replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        return "{" + ", ".join(f"{scalar(k)} = {scalar(x)}" for k, x in v.items()) + "}"

    def table(d: dict, name: str) -> None:
        # top-level dicts and the channel tables are [tables]; any other dict is an inline table
        as_table = name in ("", "channels")
        plain = {k: v for k, v in d.items() if not (as_table and isinstance(v, dict))}
        subs = {k: v for k, v in d.items() if k not in plain}
        if name:
            lines.append(f"[{name}]")
        for k, v in plain.items():
            lines.append(f"{scalar(k)} = {scalar(v)}")
        for k, v in subs.items():
            table(v, f"{name}.{scalar(k)}" if name else scalar(k))

    table(data, "")
    return "\n".join(lines) + "\n"


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(PATHS), _VALUES, st.booleans())
def test_mutated_rig_files_load_or_fail_with_a_rig_config_error(path: tuple, value, delete: bool) -> None:
    import copy

    data = copy.deepcopy(BASE)
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    try:
        text = _dump(data)
        tomllib.loads(text)
    except (tomllib.TOMLDecodeError, UnicodeEncodeError, ValueError):
        return  # the mutation is not expressible as TOML; nothing to test
    try:
        rig = parse_rig(text, "fuzz.toml")
    except hal.RigConfigError as exc:
        assert str(exc).startswith("fuzz.toml: ")
    else:
        assert len(rig.channels) == 9
        assert all(c.p_min_kpa < c.p_max_kpa for c in rig.channels)


def test_the_toml_writer_used_by_the_fuzz_test_round_trips_the_sim_file() -> None:
    assert tomllib.loads(_dump(BASE)) == BASE


def test_loop_watchdog_is_read_from_the_rig_table_and_range_checked() -> None:
    assert hal.load_rig(RIGS / "sim.toml").loop_watchdog_s == 0.25  # the default
    text = SIM.replace("control_rate_hz = 100\n", "control_rate_hz = 100\nloop_watchdog_s = 0.4\n", 1)
    assert parse_rig(text, "rig.toml").loop_watchdog_s == 0.4
    for bad in ("0.001", "60"):
        message = _bad(
            SIM.replace("control_rate_hz = 100\n", f"control_rate_hz = 100\nloop_watchdog_s = {bad}\n", 1)
        )
        assert "loop_watchdog_s" in message
