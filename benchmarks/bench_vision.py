"""Reconstruction time per 1280×960 composite frame, by stage and in total, on one core.

Wall time and the thread's CPU time are both printed: on a shared machine the wall time includes
waiting for a core. Frames are rendered beforehand (the default realism: noise, slight blur, lighting variation) from random
reachable poses, so only the pipeline is timed. ``cv2.setNumThreads(1)`` keeps OpenCV on one core, as
the target is stated for. Target: under 10 ms per frame for the colour pipeline (well ahead of a 30 fps
camera, 33 ms). The renderer's own cost (what the simulated camera spends per frame, JPEG included) is
printed beside it against the 33 ms a 30 fps stream allows. The pipeline then runs the frames
``PASSES`` times more and each frame's least CPU time is printed too: what a frame costs when no other
process interferes, the figure to compare between versions on a shared machine.

Both camera models are measured, each on frames drawn through its own calibration of the simulated rig:
the orthographic ``examples/calib/sim.toml`` (the paper's method) and the pinhole ``sim_pinhole.toml`` (its
true optics: rays, triangulation and refinement); the target is the same for both.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from kinematics.model import HandModel
from kinematics.workspace import WorkspaceDatabase
from sim.render import Renderer
from vision.calib import Calibration, load_calib, ortho_calib_path, pinhole_calib_path
from vision.reconstruct import Reconstructor

FRAMES = 60
PASSES = 5
TARGET_MS = 10.0


def run() -> list[str]:
    cv2.setNumThreads(1)
    model = HandModel()
    database = WorkspaceDatabase.build(model)
    lines: list[str] = []
    for name, path in (("orthographic", ortho_calib_path()), ("pinhole", pinhole_calib_path())):
        lines += _measure(name, load_calib(path), model, database)
    return lines


def _measure(name: str, calib: Calibration, model: HandModel, database: WorkspaceDatabase) -> list[str]:
    """The figures of one camera model: frames drawn and reconstructed through ``calib``."""
    renderer = Renderer(calib, model, seed=1)
    rng = np.random.default_rng(0)
    configs = [model.random_config(rng) for _ in range(FRAMES)]
    t0 = time.perf_counter()
    images = [renderer.render(c, frame_index=k).image for k, c in enumerate(configs)]
    render_ms = (time.perf_counter() - t0) * 1e3 / FRAMES
    t0 = time.perf_counter()
    for img in images:
        cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    jpeg_ms = (time.perf_counter() - t0) * 1e3 / FRAMES
    recon = Reconstructor(calib, model, database)
    recon.reconstruct(images[0])  # warm caches (KD-trees)
    stages: dict[str, list[float]] = {}
    wall, cpu = [], []
    for img in images:
        t = time.perf_counter()
        c = time.thread_time()
        out = recon.reconstruct(img)
        cpu.append((time.thread_time() - c) * 1e3)
        wall.append((time.perf_counter() - t) * 1e3)
        for k, v in out.timings_ms.items():
            stages.setdefault(k, []).append(v)
    # On a shared machine another process can take the core (and its caches) in the middle of any frame;
    # the least CPU time each frame took over a few passes is the figure that interference cannot inflate.
    # Stages are timed by the wall clock, so each stage of each frame takes its least over the passes too.
    best = np.array(cpu)
    best_stages = {k: np.array(v) for k, v in stages.items()}
    for _ in range(PASSES - 1):
        for i, img in enumerate(images):
            c = time.thread_time()
            out = recon.reconstruct(img)
            best[i] = min(best[i], (time.thread_time() - c) * 1e3)
            for k, v in out.timings_ms.items():
                best_stages[k][i] = min(best_stages[k][i], v)
    lines = [f"{name} model: {FRAMES} frames of {calib.width}×{calib.height}, one OpenCV thread"]
    for k, v in stages.items():
        if k != "total_ms":
            lines.append(
                f"  {k.removesuffix('_ms'):<10} mean {np.mean(v):6.2f} ms  p95 {np.percentile(v, 95):6.2f} ms"
            )
    total = float(np.mean(wall))
    lines.append(
        f"{name} reconstruct total: mean {total:.2f} ms, p95 {np.percentile(wall, 95):.2f} ms per frame "
        f"({1000.0 / total:.0f} fps); target < {TARGET_MS:.0f} ms: {'met' if total < TARGET_MS else 'NOT met'} "
        f"({total / TARGET_MS:.2f}× the target)"
    )
    lines.append(
        f"{name} reconstruct CPU time of the pipeline's thread: mean {np.mean(cpu):.2f} ms per frame "
        f"({np.mean(cpu) / TARGET_MS:.2f}× the target; wall time above includes waiting for a core)"
    )
    lines.append(
        f"{name} reconstruct CPU time, each frame's least of {PASSES} passes: mean {best.mean():.2f} ms per frame "
        f"({best.mean() / TARGET_MS:.2f}× the {TARGET_MS:.0f} ms target); by stage (least wall): "
        + ", ".join(
            f"{k.removesuffix('_ms')} {v.mean():.2f}" for k, v in best_stages.items() if k != "total_ms"
        )
    )
    cam = render_ms + jpeg_ms
    lines.append(
        f"{name} simulated camera: render {render_ms:.2f} ms + JPEG {jpeg_ms:.2f} ms = {cam:.2f} ms per frame; "
        f"30 fps needs < 33.3 ms: {'met' if cam < 33.3 else 'NOT met'}"
    )
    return lines
