"""A real terminal for system tests: one tmux server of our own (``-L``), one session running a command."""

from __future__ import annotations

import shutil
import subprocess
import time
import uuid

TMUX = shutil.which("tmux")


class TmuxTerminal:
    """Session ``session`` of ``width`` × ``height`` running ``command`` in a tmux server of our own."""

    def __init__(self, command: str, session: str = "t", width: int = 150, height: int = 45) -> None:
        self.session = session
        self.socket = f"softhand-test-{uuid.uuid4().hex[:8]}"
        self.tmux("new-session", "-d", "-s", session, "-x", str(width), "-y", str(height), command)

    def tmux(self, *args: str) -> str:
        out = subprocess.run(
            [TMUX or "tmux", "-L", self.socket, "-f", "/dev/null", *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        return out.stdout

    def screen(self) -> str:
        return self.tmux("capture-pane", "-p", "-t", self.session)

    def keys(self, *keys: str) -> None:
        self.tmux("send-keys", "-t", self.session, *keys)

    def wait_for(self, text: str, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            screen = self.screen()
            if text in screen:
                return screen
            if time.monotonic() > deadline:
                raise AssertionError(f"{text!r} did not appear within {timeout_s:g} s; the screen:\n{screen}")
            time.sleep(0.1)  # polling the terminal, with a deadline

    def close(self) -> None:
        self.tmux("kill-server")
