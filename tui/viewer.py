"""Open a run's recording in the rerun viewer without blocking the UI."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from tui.errors import TuiError


def default_viewer() -> list[str]:
    """``rerun`` from PATH, or the one installed beside this Python (rerun-sdk puts it there)."""
    found = shutil.which("rerun") or shutil.which("rerun", path=str(Path(sys.executable).parent))
    return [found] if found else []


def open_recording(
    run_dir: Path | None,
    command: Sequence[str] | None = None,
    on_exit: Callable[[int, str], None] | None = None,
) -> subprocess.Popen[bytes]:
    """Start ``command + [run_dir/trial.rrd]`` in its own session and return at once.

    ``on_exit(code, last_stderr_line)`` is called (from a reaper thread) if the viewer exits with an
    error (no display, a bad file). Raises :class:`TuiError` when there is no recording or no viewer.
    """
    if run_dir is None:
        raise TuiError("no recording yet: run a trial first, then open it (r)")
    rrd = Path(run_dir) / "trial.rrd"
    if not rrd.is_file():
        raise TuiError(f"no recording at {rrd}: the run wrote none (is the recorder on?)")
    argv = list(command) if command is not None else default_viewer()
    if not argv:
        raise TuiError(f"rerun is not installed (pip install rerun-sdk), or open {rrd} by hand")
    try:
        proc = subprocess.Popen(
            [*argv, str(rrd)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            start_new_session=True,  # the viewer outlives the TUI and does not get its Ctrl-C
        )
    except OSError as exc:
        raise TuiError(f"could not start {argv[0]}: {exc}") from exc

    def reap() -> None:
        # reading stderr to the end also waits for the viewer; it keeps the pipe from filling up
        assert proc.stderr is not None
        tail = proc.stderr.read()[-400:].decode(errors="replace").strip()
        proc.stderr.close()
        code = proc.wait()
        if code and on_exit is not None:
            on_exit(code, tail.splitlines()[-1] if tail else "")

    threading.Thread(target=reap, name="rerun-reaper", daemon=True).start()
    return proc
