"""Where a camera frame's time goes, stage by stage, on the simulated rig (used by bench_controller).

From the simulator's side, for each reconstructed frame (matched by its frame code, ``/truth/<code>``):
``sim_render`` (capture stamp → drawn and JPEG-encoded) and ``transport`` (encoded → arrival in the
controller: HTTP, the MJPEG demuxer, OpenCV's buffers). Then the controller's own stages
(``summary.json`` ``camera.stages_ms``, :data:`controller.online.STAGES`, and the recorder's ``log_*``).
All stamps are ``time.monotonic_ns()`` on this one machine, so the processes' stamps compare.

CPU per frame: each process's CPU time (user + system, ``/proc/PID/stat``) over the trial, divided by
the frames that arrived: what a frame costs whatever the machine's load.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from controller.summary import stage_figures
from evaluation.rig_truth import fetch_truth

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int | None) -> float:
    """User + system CPU time of process ``pid`` so far, s (NaN when it is gone or unknown)."""
    if pid is None:
        return float("nan")
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) * _TICK_S  # utime, stime (fields 14, 15 of stat)


def sim_stages(base: str | None, outcomes: list, t0_ns: int | None) -> dict[str, list[float]]:
    """``sim_render`` and ``transport`` (ms) of each outcome with a frame code the camera still keeps."""
    if base is None or t0_ns is None:
        return {}
    codes = [o.code for o in outcomes if o.code is not None]
    truth = fetch_truth(base, codes)
    out: dict[str, list[float]] = {"sim_render": [], "transport": [], "capture_to_pose": []}
    for o in outcomes:
        t = truth.get(o.code) if o.code is not None else None
        if t is None or "encoded_ns" not in t or not np.isfinite(o.time_s):
            continue
        arrival = t0_ns + round(o.time_s * 1e9)
        out["sim_render"].append((t["encoded_ns"] - t["time_ns"]) / 1e6)
        out["transport"].append((arrival - t["encoded_ns"]) / 1e6)
        if np.isfinite(o.latency_ms):
            out["capture_to_pose"].append((arrival - t["time_ns"]) / 1e6 + o.latency_ms)
    return out


def stage_table(sim: dict[str, list[float]], stages: dict[str, dict[str, Any]]) -> list[str]:
    """One line per stage: median and p95 ms and the frames counted, simulator's stages first."""
    figures = {**stage_figures(sim), **stages}  # the simulator's stages summed up as summary.json's are
    rows = [(name, s["median"], s["p95"], s["n"]) for name, s in figures.items()]
    lines = [f"  {'stage':<16}{'median ms':>10}{'p95 ms':>9}{'frames':>8}"]
    lines += [f"  {name:<16}{med:>10.1f}{p95:>9.1f}{n:>8d}" for name, med, p95, n in rows]
    return lines


def sim_frames_line(outcomes: list) -> str | None:
    """How many frames the simulated camera drew between the first and last reconstructed frame (their
    frame codes) against how many arrived in that span: the camera's own skips (its server sends each
    client the newest frame), which no count of the controller's can see."""
    known = [(o.frame, o.code) for o in outcomes if o.code is not None and o.frame is not None]
    if len(known) < 2:
        return None
    (f0, c0), (f1, c1) = min(known), max(known)
    drawn, arrived = c1 - c0 + 1, f1 - f0 + 1
    return (
        f"simulated camera: {drawn} frames drawn from frame code {c0} to {c1}, {arrived} of them arrived "
        f"({drawn - arrived} never sent: the server sends each client its newest frame)"
    )
