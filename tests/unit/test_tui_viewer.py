"""Opening a run's recording: the errors an operator sees when there is nothing (or nothing) to open."""

from __future__ import annotations

from pathlib import Path

import pytest

from tui.errors import TuiError
from tui.viewer import default_viewer, open_recording


def test_no_run_yet() -> None:
    with pytest.raises(TuiError, match="no recording yet"):
        open_recording(None, ["rerun"])


def test_no_recording_in_the_run(tmp_path: Path) -> None:
    with pytest.raises(TuiError, match=r"no recording at .*trial\.rrd"):
        open_recording(tmp_path, ["rerun"])


def test_a_viewer_that_cannot_start(tmp_path: Path) -> None:
    (tmp_path / "trial.rrd").write_bytes(b"")
    with pytest.raises(TuiError, match="could not start /nonexistent/rerun"):
        open_recording(tmp_path, ["/nonexistent/rerun"])


def test_no_viewer_installed(tmp_path: Path) -> None:
    (tmp_path / "trial.rrd").write_bytes(b"")
    with pytest.raises(TuiError, match="rerun is not installed"):
        open_recording(tmp_path, [])


def test_the_default_viewer_is_rerun_from_the_sdk() -> None:
    viewer = default_viewer()
    assert viewer and Path(viewer[0]).name == "rerun"
