"""checked/: key paths map to lines, every problem is reported at once, near misses are named, the shipped
JSON Schemas are the ones the models make."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from checked import FileProblems, key_lines, parse_toml, read_text
from softhand.commands.schema import FORMATS, schema
from vision.calib import Calibration, load_calib
from vision.errors import VisionError

ROOT = Path(__file__).resolve().parents[2]


def test_key_lines_follow_tables_arrays_and_inline_tables():
    text = (
        "[trial]\n"
        'name = "t"  # a comment with = and [brackets]\n'
        "[[steps]]\n"
        'kind = "set"\n'
        "pressures_kpa = { F1 = 10, F2 = 20 }\n"
        "[[steps]]\n"
        'kind = "repeat"\n'
        "  [[steps.steps]]\n"
        '  kind = "hold"\n'
        "  duration_s = 1\n"
        "values = [\n  1,\n  2,\n]\n"
        "a.b = 3\n"
    )
    lines = key_lines(text)
    assert lines[("trial", "name")] == 2
    assert lines[("steps", 0)] == 3 and lines[("steps", 0, "pressures_kpa", "F2")] == 5
    assert lines[("steps", 1)] == 6 and lines[("steps", 1, "steps", 0, "duration_s")] == 10
    assert lines[("steps", 1, "steps", 0, "values")] == 11
    assert lines[("steps", 1, "steps", 0, "a", "b")] == 15


def test_every_problem_at_once_with_lines_and_a_suggestion(tmp_path):
    text = (ROOT / "examples" / "calib" / "sim.toml").read_text(encoding="utf-8")
    text = text.replace('flip = "none"', 'flipp = "none"').replace("bits = 32", "bits = 0")
    text = text.replace("fingertip_rgb = [255, 140, 0]", "fingertip_rgb = [300, 140, -5]")
    text = text.replace("marker_radius_mm = 8.0", "marker_radius_mm = -8.0")
    path = tmp_path / "calib.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(VisionError) as info:
        load_calib(path)
    problems = str(info.value).replace(f"; {path}", f"\n{path}").splitlines()
    lines = text.splitlines()
    found = {p.split(": ", 2)[1]: p for p in problems if p.startswith(f"{path}:")}
    assert "views.back.flipp: unknown key flipp; did you mean flip?" in found["views.back.flipp"]
    assert {"markers.fingertip_rgb[1]", "markers.fingertip_rgb[3]", "markers.marker_radius_mm"} <= set(found)
    assert "frame_code.bits" in found
    for key, problem in found.items():  # each names the line the key is on
        line = int(problem.split(":")[1])
        assert key.split(".")[-1].split("[")[0] in lines[line - 1], (key, lines[line - 1])


def test_unknown_tables_and_non_finite_numbers_are_refused():
    data = parse_toml((ROOT / "examples" / "calib" / "sim.toml").read_text(encoding="utf-8"), "c.toml")
    data["imagee"] = {}
    data["views"]["top"]["origin_px"] = [float("nan"), 190.0]
    data["views"]["left"]["origin_px"] = [float("inf"), 190.0]
    with pytest.raises(VisionError) as info:
        Calibration.from_dict(data, "c.toml")
    message = str(info.value)
    assert "imagee: unknown key imagee; did you mean image?" in message
    assert message.count("must be a finite number") == 2


def test_read_text_refuses_binary_oversized_and_non_utf8(tmp_path):
    (tmp_path / "b").write_bytes(b"abc\x00def")
    (tmp_path / "l").write_bytes('name = "\xe9"'.encode("latin-1"))
    (tmp_path / "s").write_text("x" * 2000)
    with pytest.raises(FileProblems, match="binary data"):
        read_text(tmp_path / "b")
    with pytest.raises(FileProblems, match=r":1: .*not UTF-8|not UTF-8"):
        read_text(tmp_path / "l")
    with pytest.raises(FileProblems, match="larger than 1 kB"):
        read_text(tmp_path / "s", max_bytes=1024)
    with pytest.raises(FileNotFoundError):
        read_text(tmp_path / "missing")


@pytest.mark.parametrize("name", sorted(FORMATS))
def test_the_shipped_schemas_are_current(name):
    shipped = json.loads((ROOT / "docs" / "schemas" / f"{name}.json").read_text(encoding="utf-8"))
    assert shipped == schema(name), (
        f"docs/schemas/{name}.json is stale: run `softhand schema --all docs/schemas`"
    )
