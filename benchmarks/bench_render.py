"""The simulated camera's time per 1280×960 composite frame rendered, on one core, against 12 ms.

Random reachable poses through both calibrations of the simulated rig (orthographic ``sim.toml`` and the
pinhole ``sim_pinhole.toml``), with the default realism (lamp wander, noise, blur, lighting per view) and
drawn plain (``Realism.none()``: the ray casting and shading alone). Each frame is rendered ``PASSES``
times and its least CPU time (``time.thread_time``) kept: on a shared machine another process can take the
core in the middle of a frame, and the least of a few passes is the figure that cannot inflate. The
kernels' compilation (``softhand warm-up``) is paid before timing. JPEG encoding, which the live camera
adds, is sim/camera.py's and timed by bench_vision.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from kinematics.model import HandModel
from sim.render import Realism, Renderer
from vision.calib import default_calib_path, load_calib

FRAMES = 20
PASSES = 3
TARGET_MS = 12.0


def _least_ms(renderer: Renderer, configs: list, realism: Realism) -> np.ndarray:
    best = np.full(len(configs), np.inf)
    for _ in range(PASSES):
        for k, c in enumerate(configs):
            t = time.thread_time()
            renderer.render(c, realism=realism)
            best[k] = min(best[k], (time.thread_time() - t) * 1e3)
    return best


def run() -> list[str]:
    cv2.setNumThreads(1)
    model = HandModel()
    rng = np.random.default_rng(0)
    configs = [model.random_config(rng) for _ in range(FRAMES)]
    lines = []
    for name in ("sim.toml", "sim_pinhole.toml"):
        calib = load_calib(default_calib_path().parent / name)
        renderer = Renderer(calib, model, seed=1)
        renderer.render(configs[0])  # the rays of every pixel, once per view
        for label, realism in (("default realism", Realism()), ("plain", Realism.none())):
            ms = _least_ms(renderer, configs, realism)
            med = float(np.median(ms))
            lines.append(
                f"render {name} ({label}): median {med:.1f} ms CPU per frame, p95 "
                f"{float(np.percentile(ms, 95)):.1f} ms; {med / TARGET_MS:.2f} × the {TARGET_MS:.0f} ms target"
            )
    return lines
