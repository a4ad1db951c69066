"""The live viewer's addresses and its refusals (no process is started here: test_run_live does that)."""

from __future__ import annotations

import sys
from urllib.parse import unquote

import pytest

from vision.rerun_viewer import LiveViewer, ViewerError


def test_the_served_page_points_at_the_live_stream_on_loopback() -> None:
    v = LiveViewer("serve", port=45001, web_port=45002)
    assert v.url == "rerun+http://127.0.0.1:45001/proxy"
    assert v.web_url is not None and v.web_url.startswith("http://127.0.0.1:45002/?url=")
    assert unquote(v.web_url.split("url=")[1]) == v.url
    cmd = v.command()
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and "--serve-web" in cmd


def test_every_interface_is_reached_through_loopback_and_view_has_no_page() -> None:
    v = LiveViewer("view", bind="0.0.0.0", port=45003)
    assert v.url == "rerun+http://127.0.0.1:45003/proxy" and v.web_url is None
    assert "--serve-web" not in v.command()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="display detection is Linux's")
def test_view_without_a_display_says_to_serve(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ViewerError, match="--serve"):
        LiveViewer("view", port=45004).start()


def test_an_unknown_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="'view' or 'serve'"):
        LiveViewer("window")  # type: ignore[arg-type]
