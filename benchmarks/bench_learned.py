"""Learned detectors' speed: per 1280×960 frame on one core, by stage, and the whole reconstruction.

Target (issue "Real time under load"): the learned detection at most 20 ms per frame on one core
(onnxruntime with 1 intra-op and 1 inter-op thread, ``cv2.setNumThreads(1)``). Frames are rendered
under the hard conditions (bottle, murky tank), so the post-processing sees what it sees in use; the
detector runs as the reconstruction runs it (no per-finger label images, which only scoring reads).

Wall time and the thread's CPU time are both printed: on a shared machine the wall time includes
waiting for a core, and even the CPU time grows when another process shares the core's caches (or its
hyperthread). So every frame is detected in ``PASSES`` passes and its least CPU time and least wall
time are kept, the figures another process cannot inflate; the target is judged on both (CPU time:
what a frame costs on a core of its own; wall time: what it took here).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from evaluation.conditions import HARD_REALISM
from kinematics import HandModel
from sim.render import Bottle, Renderer
from vision.calib import sim_calib
from vision.detect import ColourDetector
from vision.learned.detector import LearnedDetector
from vision.reconstruct import Reconstructor
from vision.store import load_workspace

FRAMES = 60
PASSES = 3
TARGET_MS = 20.0


def _verdict(ms: float) -> str:
    return f"{ms / TARGET_MS:.2f}× the {TARGET_MS:.0f} ms target ({'met' if ms <= TARGET_MS else 'NOT met'})"


def run() -> list[str]:
    cv2.setNumThreads(1)
    calib = sim_calib()
    model = HandModel()
    renderer = Renderer(calib, model, HARD_REALISM, seed=11)
    rng = np.random.default_rng(11)
    frames = [
        renderer.render(model.random_config(rng), bottle=Bottle.random(rng)).image for _ in range(FRAMES)
    ]
    learned = LearnedDetector()
    colour = ColourDetector()
    lines = [f"frames: {FRAMES} of {calib.width}×{calib.height} (hard conditions), one thread"]
    wall: dict[str, np.ndarray] = {}
    cpu: dict[str, np.ndarray] = {}
    for det in (colour, learned):
        det.detect(frames[0], calib)  # warm-up
        w, c = np.full(FRAMES, np.inf), np.full(FRAMES, np.inf)
        stages: dict[str, np.ndarray] = {}
        for _ in range(PASSES):
            for k, f in enumerate(frames):
                t = time.perf_counter()
                t_cpu = time.thread_time()
                d = det.detect(f, calib)
                c[k] = min(c[k], (time.thread_time() - t_cpu) * 1e3)
                w[k] = min(w[k], (time.perf_counter() - t) * 1e3)
                for s, ms in d.timings_ms.items():
                    least = stages.setdefault(s, np.full(FRAMES, np.inf))
                    least[k] = min(least[k], ms)
        wall[det.name], cpu[det.name] = w, c
        lines.append(
            f"{det.name} detection: wall median {np.median(w):.1f} ms, p95 {np.percentile(w, 95):.1f} ms; "
            f"CPU median {np.median(c):.1f} ms, p95 {np.percentile(c, 95):.1f} ms per frame "
            f"(least of {PASSES} passes)"
        )
        lines.append(
            "  by stage (wall, median of the least): "
            + ", ".join(f"{s.removesuffix('_ms')} {np.median(v):.1f} ms" for s, v in stages.items())
        )
    med_cpu, med_wall = float(np.median(cpu["learned"])), float(np.median(wall["learned"]))
    lines.append(f"learned detection, CPU time: {med_cpu:.1f} ms = {_verdict(med_cpu)}")
    lines.append(f"learned detection, wall time: {med_wall:.1f} ms = {_verdict(med_wall)}")
    lines.append(f"learned / colour detection (CPU): {med_cpu / float(np.median(cpu['colour'])):.2f}")
    database, _, _ = load_workspace(model)
    recon = Reconstructor(calib, model, database, detector=learned)
    recon.reconstruct(frames[0])
    totals, totals_cpu = np.full(FRAMES, np.inf), np.full(FRAMES, np.inf)
    for _ in range(PASSES):
        for k, f in enumerate(frames):
            t = time.perf_counter()
            t_cpu = time.thread_time()
            recon.reconstruct(f)
            totals_cpu[k] = min(totals_cpu[k], (time.thread_time() - t_cpu) * 1e3)
            totals[k] = min(totals[k], (time.perf_counter() - t) * 1e3)
    lines.append(
        f"whole reconstruction with the learned detector: wall median {np.median(totals):.1f} ms, "
        f"CPU median {np.median(totals_cpu):.1f} ms per frame (least of {PASSES} passes)"
    )
    return lines
