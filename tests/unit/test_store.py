"""Geometry files and the workspace cache."""

from __future__ import annotations

import numpy as np
import pytest

from kinematics import HandModel
from vision.store import StoreError, load_geometry, load_workspace, read_workspace, save_workspace


def test_workspace_is_cached_and_rebuilt_when_stale(tmp_path):
    model = HandModel()
    path = tmp_path / "ws.npz"
    db, p, built = load_workspace(model, 300, path)
    assert built and p == path and path.exists()
    again, _, built = load_workspace(model, 300, path)
    assert not built
    np.testing.assert_array_equal(again["F1"].tips, db["F1"].tips)
    # Another size at the same path: stale, rebuilt.
    bigger, _, built = load_workspace(model, 600, path)
    assert built and bigger.points == 600
    # Another geometry: stale, rebuilt.
    (tmp_path / "hand.toml").write_text("[fingers.F1]\nlength_mm = 90.0\n")
    other = HandModel(load_geometry(tmp_path / "hand.toml"))
    _, _, built = load_workspace(other, 600, path)
    assert built


def test_damaged_file_is_rebuilt_and_reported(tmp_path):
    path = tmp_path / "ws.npz"
    path.write_bytes(b"not an npz")
    with pytest.raises(StoreError, match="cannot read the workspace database"):
        read_workspace(path)
    db, _, built = load_workspace(HandModel(), 200, path)
    assert built and read_workspace(path).points == 200
    save_workspace(db, path)


def test_missing_file_says_how_to_build(tmp_path):
    with pytest.raises(StoreError, match="softhand workspace build"):
        read_workspace(tmp_path / "none.npz")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[fingers.F1\nlength_mm = 3", "not valid TOML"),
        ("[fingers.F9]\nlength_mm = 3.0\n", "is not a finger"),
        ("[palm.P1]\nrange_deg = [50, 0]\n", "out of order"),
    ],
)
def test_bad_geometry_file_names_the_file(tmp_path, text, message):
    path = tmp_path / "hand.toml"
    path.write_text(text)
    with pytest.raises(StoreError, match=message) as info:
        load_geometry(path)
    assert "hand.toml" in str(info.value)
