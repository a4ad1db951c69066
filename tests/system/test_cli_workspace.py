"""The ``softhand workspace`` commands as a user runs them: a real process, real files."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def softhand(*args: str, cache, check: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ, SOFTHAND_CACHE=str(cache))
    result = subprocess.run(
        [sys.executable, "-m", "softhand", *args], capture_output=True, text=True, env=env, timeout=120
    )
    if check:
        assert result.returncode == 0, result.stderr
    return result


@pytest.mark.timeout(120)
def test_build_then_info(tmp_path):
    out = json.loads(softhand("workspace", "build", "--points", "4000", "--json", cache=tmp_path).stdout)
    assert out["built"] is True
    assert set(out["fingers"]) == {"F1", "F2", "F3", "F4", "F5", "F6"}
    for f in out["fingers"].values():
        assert abs(f["points"] - 4000) / 4000 < 0.06
    again = json.loads(softhand("workspace", "build", "--points", "4000", "--json", cache=tmp_path).stdout)
    assert again["built"] is False
    info = json.loads(softhand("workspace", "info", "--json", cache=tmp_path).stdout)
    assert info["matches_geometry"] is True and info["total_points"] == out["total_points"]
    text = softhand("workspace", "info", cache=tmp_path).stdout
    assert "F5" in text and "slope" in text


def test_help_lists_the_commands(tmp_path):
    text = softhand("--help", cache=tmp_path).stdout
    assert "workspace" in text and "demo" in text


def test_bad_input_is_one_clear_line(tmp_path):
    result = softhand(
        "workspace", "info", "--path", str(tmp_path / "missing.npz"), cache=tmp_path, check=False
    )
    assert result.returncode == 2
    assert "no workspace database here" in result.stderr and "Traceback" not in result.stderr
    (tmp_path / "hand.toml").write_text("[fingers.F1]\nlength_mm = -1.0\n")
    result = softhand(
        "workspace", "build", "--geometry", str(tmp_path / "hand.toml"), cache=tmp_path, check=False
    )
    assert result.returncode == 2 and "length_mm must be positive" in result.stderr


def test_a_damaged_database_says_how_to_rebuild_that_very_file(tmp_path):
    bad = tmp_path / "db.npz"
    bad.write_bytes(b"not a numpy archive")
    result = softhand("workspace", "info", "--path", str(bad), cache=tmp_path, check=False)
    assert result.returncode == 2 and "allow_pickle" not in result.stderr, result.stderr
    assert f"rebuild it with `softhand workspace build --path {bad} --force`" in result.stderr, result.stderr
