"""Helpers for the controller's system tests: a rig file pointing at a running sim, short trials,
``softhand run`` in a subprocess, and reading a recording back with rerun's own reader."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from rerun.chunk import RrdReader

from sim.process import ROOT
from tests.system.simrig import SIM_TOML, SimRig

SHORT_BIDIRECTIONAL = """\
[trial]
name = "short bidirectional grasp"

[[steps]]
kind = "mark"
name = "rest"
[[steps]]
kind = "hold"
duration_s = 0.4
[[steps]]
kind = "mark"
name = "grasp"
[[steps]]
kind = "ramp"
pressures_kpa = { F1 = 110, F2 = 110, F5 = 90, P1 = 40, P2 = 30 }
duration_s = 1.2
[[steps]]
kind = "mark"
name = "hold"
[[steps]]
kind = "hold"
duration_s = 0.6
[[steps]]
kind = "mark"
name = "bidirectional"
[[steps]]
kind = "ramp"
pressures_kpa = { F3 = -45, F4 = -45, F6 = 80, P3 = 30 }
duration_s = 1.0
[[steps]]
kind = "hold"
duration_s = 0.6
[[steps]]
kind = "mark"
name = "release"
[[steps]]
kind = "ramp"
pressures_kpa = { F1 = 0, F2 = 0, F3 = 0, F4 = 0, F5 = 0, F6 = 0, P1 = 0, P2 = 0, P3 = 0 }
duration_s = 0.8
[[steps]]
kind = "hold"
duration_s = 0.4
"""


def rig_file(sim: SimRig, folder: Path, **sections: str) -> Path:
    """sim.toml with the transport pointed at ``sim`` (and its camera URL when it has one)."""
    text = SIM_TOML.read_text(encoding="utf-8")
    host, port = sim.address()
    text = re.sub(r"(?m)^port = \d+", f"port = {port}", text, count=1)
    text = re.sub(r'(?m)^host = "[^"]*"', f'host = "{host}"', text, count=1)
    if "camera" in sim.endpoints:
        text = re.sub(r'(?m)^source = "[^"]*"', f'source = "{sim.endpoints["camera"]}"', text, count=1)
    for old, new in sections.items():
        text = text.replace(old, new)
    path = folder / "rig.toml"
    path.write_text(text, encoding="utf-8")
    return path


def softhand(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "softhand", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def wait_for(predicate, timeout_s: float, poll_s: float = 0.02):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    return predicate()


def rrd_contents(path: Path) -> tuple[Counter, set[str], dict[str, int]]:
    """(rows per entity, timelines, rows per entity on the ``frame`` timeline) from rerun's reader."""
    rows: Counter = Counter()
    frame_rows: Counter = Counter()
    timelines: set[str] = set()
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] += chunk.num_rows
        names = chunk.timeline_names
        timelines.update(names)
        if "frame" in names:
            frame_rows[chunk.entity_path] += chunk.num_rows
    return rows, timelines, dict(frame_rows)
