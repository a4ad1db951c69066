"""A live rerun viewer beside a recording: rerun's own binary in a process group of its own, on loopback.

``softhand run --view`` starts the native viewer, ``--serve`` the web viewer; either listens for the
recording's gRPC stream (:func:`vision.rerun_log.open_recording`'s ``live_url``) while the recording also
goes to its file. rerun-sdk 0.41's in-process server (``rr.serve_grpc``) listens on every interface and
has no bind address, so the viewer is rerun's command line with ``--bind`` (loopback unless asked).

``rerun`` is a launcher that starts the viewer binary as its own child and does not pass signals on: the
viewer runs in a session (process group) of its own, so a Ctrl-C at the terminal does not reach it, and
:meth:`LiveViewer.stop` ends the whole group.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Literal
from urllib.parse import quote

from vision.errors import VisionError

Mode = Literal["view", "serve"]


class ViewerError(VisionError):
    """The live viewer could not start (no rerun binary, no display, a port in use)."""


def rerun_executable() -> str:
    """``rerun`` installed beside this Python (rerun-sdk puts it there), else the one on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError("rerun is not installed (pip install rerun-sdk): no live view possible")
    return found


def has_display() -> bool:
    """Whether a native window can open here (Linux: X11 or Wayland; other systems: assumed)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def free_port(bind: str) -> int:
    """A TCP port free on ``bind`` now (the OS's choice)."""
    with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET) as s:
        s.bind((bind, 0))
        return int(s.getsockname()[1])


class LiveViewer:
    """rerun's viewer, listening for one live recording: ``mode`` "view" (native window) or "serve" (the
    web viewer over HTTP). ``bind``: the address its servers listen on; ``port`` (gRPC) and
    ``web_port`` (HTTP, "serve" only): 0 picks free ones."""

    def __init__(self, mode: Mode, bind: str = "127.0.0.1", port: int = 0, web_port: int = 0) -> None:
        if mode not in ("view", "serve"):
            raise ValueError(f"live viewer mode {mode!r} is not 'view' or 'serve'")
        self.mode = mode
        self.bind = bind
        self.port = port or free_port(bind)
        self.web_port = (web_port or free_port(bind)) if mode == "serve" else None
        self.proc: subprocess.Popen[bytes] | None = None
        self._log: Any = None  # the viewer's output, a temporary file from start() to stop()

    @property
    def host(self) -> str:
        """The address a client on this machine connects to (loopback when bound to every interface)."""
        if self.bind in ("0.0.0.0", "::", ""):
            return "127.0.0.1"
        return f"[{self.bind}]" if ":" in self.bind else self.bind

    @property
    def url(self) -> str:
        """The gRPC address a recording streams to (and another viewer connects to)."""
        return f"rerun+http://{self.host}:{self.port}/proxy"

    @property
    def web_url(self) -> str | None:
        """The web viewer's page, already pointed at the live stream ("serve" only)."""
        if self.web_port is None:
            return None
        return f"http://{self.host}:{self.web_port}/?url={quote(self.url, safe='')}"

    def command(self) -> list[str]:
        cmd = [rerun_executable(), "--bind", self.bind, "--port", str(self.port)]
        if self.mode == "serve":
            cmd += ["--serve-web", "--web-viewer-port", str(self.web_port)]
        else:
            cmd += ["--expect-data-soon"]
        return cmd

    def start(self, timeout_s: float = 20.0) -> LiveViewer:
        """Start the viewer and wait (at most ``timeout_s``) until its gRPC server accepts connections."""
        if self.mode == "view" and not has_display():
            raise ViewerError(
                "no display here (neither DISPLAY nor WAYLAND_DISPLAY is set): use --serve and open the "
                "address it prints in a browser"
            )
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 -- the viewer writes to it until stop()
        self.proc = subprocess.Popen(
            self.command(),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=self._log,
            start_new_session=True,
        )
        deadline = time.monotonic() + timeout_s
        while not self._accepting():
            if self.proc.poll() is not None:
                raise ViewerError(f"the rerun viewer exited at start ({self.proc.returncode}): {self.tail()}")
            if time.monotonic() > deadline:
                self.stop()
                raise ViewerError(f"the rerun viewer did not listen on {self.url} in {timeout_s:g} s")
            time.sleep(0.05)  # polling a port that is about to open, with a deadline
        return self

    def _accepting(self) -> bool:
        with contextlib.suppress(OSError), socket.create_connection((self.host.strip("[]"), self.port), 0.2):
            return True
        return False

    def tail(self) -> str:
        """The last line the viewer wrote (its error, when it failed)."""
        if self._log is None:
            return ""
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        return lines[-1][-300:] if lines else ""

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def detach(self) -> None:
        """Leave the viewer running on its own (a native window the user closes when done)."""
        self.proc = None
        self._close_log()

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the viewer's whole process group (SIGTERM, then SIGKILL after ``timeout_s``). Idempotent."""
        if self.proc is None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout_s)
                break
            except subprocess.TimeoutExpired:
                continue
        self.proc = None
        self._close_log()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None
