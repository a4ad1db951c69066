"""``softhand replay --web`` as a user runs it: rerun's web viewer on loopback, ended with softhand.

The viewer is rerun's own binary, started by softhand; a SIGTERM to softhand (a session closing, a service
manager stopping it) must not leave the viewer's servers running behind it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rerun as rr


def descendants(pid: int) -> list[int]:
    """Every process below ``pid``: its children, theirs, and so on (from /proc)."""
    parent: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                status = (entry / "status").read_text()
            except OSError:
                continue
            parent[int(entry.name)] = next(
                int(line.split()[1]) for line in status.splitlines() if line.startswith("PPid:")
            )
    found, frontier = [], [pid]
    while frontier:
        here = frontier.pop()
        below = [p for p, pp in parent.items() if pp == here]
        found += below
        frontier += below
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in state


def listening_addresses() -> set[str]:
    """Local addresses of every listening TCP socket (IPv4), as hex ``ADDR:PORT`` of /proc/net/tcp."""
    rows = Path("/proc/net/tcp").read_text().splitlines()[1:]
    return {r.split()[1] for r in rows if r.split()[3] == "0A"}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.timeout(90)
def test_sigterm_ends_the_web_viewer_it_started(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    rec = rr.RecordingStream("softhand", recording_id="replay-test")
    rec.save(run / "trial.rrd")
    rec.log("probe", rr.Scalars(1.0))
    rec.flush()
    before = listening_addresses()
    log = tmp_path / "replay.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "softhand", "replay", str(run), "--web"], stdout=out, stderr=out
        )
    try:
        deadline = time.monotonic() + 40
        viewer: list[int] = []
        while len(viewer) < 2 or not (listening_addresses() - before):  # the launcher and the viewer
            assert proc.poll() is None, log.read_text()[-2000:]
            assert time.monotonic() < deadline, "the web viewer did not start listening"
            viewer = descendants(proc.pid)
            time.sleep(0.2)  # polling the process table, with a deadline
        new = listening_addresses() - before
        assert all(a.startswith("0100007F:") for a in new), f"a viewer server listens beyond loopback: {new}"
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
        deadline = time.monotonic() + 15
        while any(alive(pid) for pid in viewer):
            assert time.monotonic() < deadline, "the viewer outlived softhand's SIGTERM"
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in descendants(proc.pid):
            os.kill(pid, signal.SIGKILL)
