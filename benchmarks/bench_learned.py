"""Learned detectors' speed: per 1280×960 frame on one core, by stage, and the whole reconstruction.

Target (issue "Learned detectors"): the learned detection under 25 ms per frame on one core
(onnxruntime with 1 intra-op and 1 inter-op thread). Frames are rendered under the hard conditions
(bottle, murky tank), so the post-processing sees what it sees in use.
"""

from __future__ import annotations

import time

import numpy as np

from kinematics import HandModel
from softhand.store import load_workspace
from vision.calib import sim_calib
from vision.detect import ColourDetector
from vision.learned.conditions import HARD_REALISM
from vision.learned.detector import LearnedDetector
from vision.reconstruct import Reconstructor
from vision.render import Bottle, Renderer

FRAMES = 60
TARGET_MS = 25.0


def run() -> list[str]:
    calib = sim_calib()
    model = HandModel()
    renderer = Renderer(calib, model, HARD_REALISM, seed=11)
    rng = np.random.default_rng(11)
    frames = [
        renderer.render(model.random_config(rng), bottle=Bottle.random(rng)).image for _ in range(FRAMES)
    ]
    learned = LearnedDetector()
    colour = ColourDetector()
    lines = []
    per: dict[str, np.ndarray] = {}
    for det in (colour, learned):
        det.detect(frames[0], calib)  # warm-up
        times = np.empty(FRAMES)
        stages: dict[str, list[float]] = {}
        for k, f in enumerate(frames):
            t = time.perf_counter()
            d = det.detect(f, calib)
            times[k] = (time.perf_counter() - t) * 1e3
            for s, ms in d.timings_ms.items():
                stages.setdefault(s, []).append(ms)
        per[det.name] = times
        lines.append(
            f"{det.name} detection: median {np.median(times):.1f} ms, p95 {np.percentile(times, 95):.1f} ms "
            f"per frame ({1e3 / np.median(times):.0f} frames/s on one core)"
        )
        lines.append(
            "  by stage: "
            + ", ".join(f"{s.removesuffix('_ms')} {np.median(v):.1f} ms" for s, v in stages.items())
        )
    med = float(np.median(per["learned"]))
    lines.append(
        f"learned detection / target ({TARGET_MS:.0f} ms): {med / TARGET_MS:.2f} "
        f"({'within' if med <= TARGET_MS else 'over'} target); learned / colour: "
        f"{med / float(np.median(per['colour'])):.2f}"
    )
    database, _, _ = load_workspace(model)
    recon = Reconstructor(calib, model, database, detector=learned)
    recon.reconstruct(frames[0])
    totals = []
    for f in frames:
        t = time.perf_counter()
        recon.reconstruct(f)
        totals.append((time.perf_counter() - t) * 1e3)
    lines.append(
        f"whole reconstruction with the learned detector: median {np.median(totals):.1f} ms per frame"
    )
    return lines
