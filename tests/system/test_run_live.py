"""``softhand run --serve``: the trial streamed live to rerun's web viewer on loopback, beside trial.rrd.

A second rerun client (``rerun download``, rerun's own command line) connects to the served gRPC stream
while the trial runs and saves what it receives; the server stops with the run, so whatever the client
saved arrived during the trial. Read back with rerun's reader, it holds the trial's entities, as many
pressure rows as the file, the run's recording id and the blueprint.
"""

from __future__ import annotations

import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from tests.system.runhelp import SHORT_BIDIRECTIONAL, rig_file, rrd_contents, softhand, wait_for
from tests.system.simrig import SimRig

LIVE = re.compile(r"live view: open (http://\S+) in a browser")


def _lines(stream, into: list[str]) -> threading.Thread:
    def read() -> None:
        for line in stream:
            into.append(line)

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return t


def _listening(port: int) -> set[str]:
    """The local addresses (hex, /proc/net/tcp) listening on ``port``."""
    rows = [r.split() for r in Path("/proc/net/tcp").read_text().splitlines()[1:]]
    return {r[1].split(":")[0] for r in rows if r[3] == "0A" and int(r[1].split(":")[1], 16) == port}


def _served_run(tmp_path: Path, rig: Path, trial: Path, attempt: int) -> tuple[int, str, str, Path, int]:
    """One ``softhand run --serve`` with a ``rerun download`` client on its stream: (exit code, stdout,
    stderr, the client's folder, the gRPC port)."""
    rerun = Path(sys.executable).with_name("rerun")
    client_dir = tmp_path / f"client{attempt}"
    proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(tmp_path / "runs"), "--serve")
    err: list[str] = []
    reader = _lines(proc.stderr, err)
    try:
        found = wait_for(lambda: next((m for m in map(LIVE.search, err) if m), None), 60.0, 0.05)
        assert found, "".join(err)[-3000:]
        grpc = re.search(r"url=(\S+)", found.group(1)).group(1)
        url = grpc.replace("%2B", "+").replace("%3A", ":").replace("%2F", "/")
        port = int(re.search(r":(\d+)/proxy", url).group(1))
        assert url.startswith("rerun+http://127.0.0.1:")
        assert _listening(port) == {"0100007F"}, "the live viewer listens beyond loopback"
        client = subprocess.Popen(
            [str(rerun), "download", url, "-o", str(client_dir)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        out = proc.stdout.read()  # stderr is the reader thread's
        proc.wait(150)
        reader.join(5)
        # the server stopped with the run: the client's stream ends, and it saves what it got
        _, client_err = client.communicate(timeout=30)
        assert client.returncode == 0, client_err[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        reader.join(5)
        proc.stdout.close()
        proc.stderr.close()
    return proc.returncode, out, "".join(err), client_dir, port


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.timeout(400)
def test_a_served_trial_reaches_a_client_while_it_runs(tmp_path: Path) -> None:
    with SimRig(camera=True, fps=15.0) as sim:
        rig = rig_file(sim, tmp_path)
        trial = tmp_path / "trial.toml"
        trial.write_text(SHORT_BIDIRECTIONAL, encoding="utf-8")
        for attempt in range(2):
            code, out, err, client_dir, port = _served_run(tmp_path, rig, trial, attempt)
            # a start refused before the trial began (on a crowded machine, a link starved of its timeouts:
            # issue 14, not the live view) gets one more try; any other exit fails below
            if not (code == 2 and "running " not in err):
                break
        # done, or a loop-watchdog fault on a crowded machine (the loop's timing is not this test's):
        # either way the trial ran and was recorded
        assert code in (0, 3), err[-3000:]
        assert not _listening(port), "the live viewer outlived the run"
    run_dir = Path(re.search(r"run folder: (.+)", out).group(1))
    served, _, _ = rrd_contents(client_dir / "output.rrd")
    saved, _, _ = rrd_contents(run_dir / "trial.rrd")
    assert served["/rig/pressure_kpa/F1"] == saved["/rig/pressure_kpa/F1"] > 0
    assert served["/runner/state"] >= 2 and served["/camera/image"] > 0 and served["/hand/frame"] == 1
    assert served["/vision/ok"] == saved["/vision/ok"] > 0
    live = RrdReader(client_dir / "output.rrd")
    assert live.recordings()[0].recording_id == RrdReader(run_dir / "trial.rrd").recordings()[0].recording_id
