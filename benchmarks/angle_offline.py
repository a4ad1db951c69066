"""Angle steps through the simulated camera, off the clock (``bench_angle``'s section 0b).

The angle controller on the simulator's plant stepped at 100 Hz in this process, as in the model-camera
section, but each pose is the reconstruction's: the plant's true pose rendered (sim.render), JPEG-coded
as the simulated camera streams it and reconstructed by the online pipeline, every 1/30 s and handed to
the controller ``LATENCY_S`` after its capture. The laws are identified the same way first
(:func:`benchmarks.identify_offline.identify_offline`: the sweep through the camera). Nothing waits for a
core, so a loaded machine changes how long it takes, not its figures: what the reconstruction and the
identification leave of the controller's figures, apart from the live camera's latency and drops.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from actuation import nominal_laws
from benchmarks.bench_angle import HOLD_S, STEADY_S, STEPS, WEAR, _ModelLoop
from benchmarks.identify_offline import identify_offline
from controller.angle import AngleController
from kinematics.model import HandModel
from sim.plant import PlantParams
from sim.render import Renderer
from vision.calib import load_calib, ortho_calib_path
from vision.reconstruct import Reconstructor
from vision.store import load_workspace

LATENCY_S = 0.05


class CameraLoop(_ModelLoop):
    """:class:`~benchmarks.bench_angle._ModelLoop` with poses from the renderer and the reconstruction."""

    def __init__(self, controller: AngleController, params: PlantParams, camera: tuple) -> None:
        super().__init__(controller, params, latency_s=LATENCY_S, noise_deg=0.0)
        self.renderer, self.recon = camera
        self.frames = 0

    def pose(self) -> np.ndarray:
        image = self.renderer.render(self.plant.hand_config()[1], frame_index=self.frames).image
        self.frames += 1
        _, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        return np.asarray(self.recon.reconstruct(cv2.imdecode(jpeg, cv2.IMREAD_COLOR)).theta_deg, float)


def offline_lines() -> list[str]:
    """One line per step and hand (new, worn by WEAR on the new hand's laws): the closed loop's figures
    against the plant's true θ, as bench_angle's (targets: median ≤ 1.0°, p95 ≤ 2.0°, overshoot ≤ 3°)."""
    model = HandModel()
    calib = load_calib(ortho_calib_path())
    camera = (Renderer(calib, model, seed=5), Reconstructor(calib, model, load_workspace(model)[0]))
    laws = {**nominal_laws(), **{c: f.law for c, f in identify_offline(PlantParams()).items()}}
    lines = []
    for label, params in (("new", PlantParams()), (f"wear {WEAR}", replace(PlantParams(), wear=WEAR))):
        for size, start in STEPS:
            loop = CameraLoop(AngleController(laws, np.full(9, -60.0), np.full(9, 150.0)), params, camera)
            if start:
                loop.run(2.0, start)
            th = loop.run(HOLD_S, start + size) - (start + size)
            err = np.abs(th[-round(STEADY_S * 100) :]).ravel()
            outside = [np.nonzero(np.abs(th[:, j]) > 2.0)[0] for j in range(th.shape[1])]
            settle = max(((o[-1] + 1) * 0.01 if len(o) else 0.0) for o in outside)
            m, p, ov = np.median(err), np.percentile(err, 95), max(0.0, float(th.max()))
            lines.append(
                f"camera off the clock, {label}, step {size:g}°: closed median {m:.2f}° ({m:.2f}× 1.0°), "
                f"p95 {p:.2f}° ({p / 2:.2f}× 2.0°), settling {settle:.2f} s, overshoot {ov:.2f}° "
                f"({ov / 3:.2f}× 3°)"
            )
    return lines


__all__ = ["CameraLoop", "offline_lines"]
