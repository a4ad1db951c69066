"""The analysis config: the example TOML is the defaults; bad keys and values are named."""

from __future__ import annotations

from pathlib import Path

import pytest

from analysis.config import AnalysisConfig, config_from_dict, load_config
from analysis.errors import AnalysisError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "analysis" / "default.toml"


def test_example_equals_defaults():
    assert load_config(EXAMPLE) == AnalysisConfig()
    cfg = AnalysisConfig()
    assert cfg.smoothing.polyorder == 1  # the paper's order
    assert {i.kind for i in cfg.efficacy.indexes} == {"bending", "distance"}  # the paper's two indexes


def test_partial_config_keeps_other_defaults():
    cfg = config_from_dict({"smoothing": {"window_frames": 21}})
    assert cfg.smoothing.window_frames == 21 and cfg.smoothing.polyorder == 1
    assert cfg.efficacy == AnalysisConfig().efficacy


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"smoothing": {"windw": 3}}, "unknown key.*windw"),
        ({"smoothin": {}}, "unknown section.*smoothin"),
        ({"smoothing": {"window_frames": 10}}, "odd"),
        ({"smoothing": {"window_frames": "11"}}, "expected int"),
        ({"human": {"units": "inch"}}, "units"),
        ({"efficacy": {"index": [{"kind": "bend"}]}}, "kind must be"),
        (
            {
                "efficacy": {
                    "index": [
                        {
                            "kind": "distance",
                            "fingers": ["F5", "F1"],
                            "group": "front",
                            "worst_deg": 1,
                            "best_deg": 2,
                        }
                    ]
                }
            },
            "missing key.*best_mm",
        ),
        (
            {
                "efficacy": {
                    "index": [
                        {"kind": "bending", "finger": "F1", "group": "front", "worst_deg": 5, "best_deg": 5}
                    ]
                }
            },
            "zero range",
        ),
        (
            {
                "efficacy": {
                    "index": [
                        {"kind": "bending", "finger": "F9", "group": "front", "worst_deg": 0, "best_deg": 5}
                    ]
                }
            },
            "F9",
        ),
        (
            {
                "efficacy": {
                    "index": [
                        {"kind": "bending", "finger": "F1", "group": "side", "worst_deg": 0, "best_deg": 5}
                    ]
                }
            },
            "group must be",
        ),
    ],
)
def test_bad_configs_are_named(data, match):
    with pytest.raises(AnalysisError, match=match):
        config_from_dict(data, "x.toml")


def test_bad_files(tmp_path):
    with pytest.raises(AnalysisError, match="does not exist"):
        load_config(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[smoothing\n")
    with pytest.raises(AnalysisError, match="not valid TOML"):
        load_config(tmp_path / "bad.toml")
