"""The training set: view crops rendered by the simulated rig's renderer, randomised, with their targets.

Poses are drawn as ``softhand eval-vision`` draws them (``HandModel.random_config``, a bottle in half of
the frames), but from their own seed stream (:data:`TRAIN_SEED`), so evaluation frames are never training
frames. Each frame is rendered clean with labels, then every view crop gets its own domain randomisation
(:func:`training.augment.augment`). The last ``val_share`` of the frames is held out.

Per crop (S = model input size, G = S / 4 the keypoint grid):

* ``images`` (S, S, 3) uint8 BGR, as :func:`vision.learned.preprocess.resize_view` makes them;
* ``classes`` (S, S) uint8: 0 background (and bottle), 1..6 finger F1..F6 (body and its ball), 7 palm,
  the class covering most of each model pixel, as seen through the bottle's wall
  (:mod:`evaluation.truth`);
* ``marker`` (S, S) uint8: the share (0..255) of each model pixel covered by a fingertip ball;
* ``tips`` (6, 3) float32: grid coordinates (x, y) of each fingertip centre and 1 where its ball is at
  least half visible in the view (0: no target).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from evaluation.truth import seen_labels
from kinematics.model import HandModel
from kinematics.names import FINGERS
from sim.render import LABEL_FINGER, LABEL_MARKER, LABEL_PALM, Bottle, Realism, Renderer
from training.augment import augment
from vision.calib import Calibration, sim_calib
from vision.learned.preprocess import resize_view, view_to_grid

TRAIN_SEED = 20261212
N_CLASSES = 8  # background, F1..F6, palm


@dataclass
class CropSet:
    images: np.ndarray  # (n, S, S, 3) uint8
    classes: np.ndarray  # (n, S, S) uint8
    marker: np.ndarray  # (n, S, S) uint8
    tips: np.ndarray  # (n, 6, 3) float32
    views: list[str]
    frame_of: np.ndarray  # (n,) frame index

    def __len__(self) -> int:
        return len(self.images)

    def subset(self, idx: np.ndarray) -> CropSet:
        return CropSet(
            self.images[idx],
            self.classes[idx],
            self.marker[idx],
            self.tips[idx],
            [self.views[i] for i in idx],
            self.frame_of[idx],
        )


def class_map(labels: np.ndarray) -> np.ndarray:
    """A renderer label image (h, w) uint8 → training classes (h, w) uint8 (see the module docstring)."""
    lut = np.zeros(256, np.uint8)
    for i in range(len(FINGERS)):
        lut[LABEL_FINGER + i] = 1 + i
        lut[LABEL_MARKER + i] = 1 + i
    lut[LABEL_PALM] = 7
    return lut[labels]


def downscale_classes(classes: np.ndarray, size: int) -> np.ndarray:
    """Classes (h, w) → (size, size): per model pixel the class covering most of its area."""
    area = np.stack(
        [
            cv2.resize((classes == c).astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
            for c in range(N_CLASSES)
        ]
    )
    return np.argmax(area, axis=0).astype(np.uint8)


def build(
    frames: int,
    size: int = 128,
    seed: int = TRAIN_SEED,
    calib: Calibration | None = None,
    bottle_share: float = 0.5,
    progress: bool = False,
) -> CropSet:
    """Render ``frames`` frames and cut every view into a training crop (module docstring)."""
    calib = calib or sim_calib()
    model = HandModel()
    renderer = Renderer(calib, model, Realism.none(), seed=seed)
    rng = np.random.default_rng(seed)
    grid = size // 4
    n = frames * len(calib.views)
    images = np.empty((n, size, size, 3), np.uint8)
    classes = np.empty((n, size, size), np.uint8)
    marker = np.empty((n, size, size), np.uint8)
    tips = np.zeros((n, len(FINGERS), 3), np.float32)
    views: list[str] = []
    frame_of = np.empty(n, np.int32)
    k = 0
    for f in range(frames):
        config = model.random_config(rng)
        bottle = Bottle.random(rng) if rng.random() < bottle_share else None
        res = renderer.render(config, bottle=bottle, labels=True)
        seen, seen_visible = seen_labels(renderer, res)
        for name, view in calib.views.items():
            lab = seen[name]
            h, w = lab.shape
            crop = augment(view.crop(res.image), lab, rng, strength=float(rng.uniform(0.1, 1.0)))
            images[k] = resize_view(crop, size)
            classes[k] = downscale_classes(class_map(lab), size)
            ball = ((lab >= LABEL_MARKER) & (lab < LABEL_MARKER + len(FINGERS))).astype(np.float32)
            marker[k] = np.round(255 * cv2.resize(ball, (size, size), interpolation=cv2.INTER_AREA))
            uv = view.from_composite(res.tips_px[name])
            inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
            tips[k, :, :2] = view_to_grid(uv, (w, h), (grid, grid))
            tips[k, :, 2] = (seen_visible[name] & inside).astype(np.float32)
            views.append(name)
            frame_of[k] = f
            k += 1
        if progress and (f + 1) % 100 == 0:
            print(f"  rendered {f + 1}/{frames} frames", flush=True)
    return CropSet(images, classes, marker, tips, views, frame_of)


def split(data: CropSet, val_share: float = 0.1) -> tuple[CropSet, CropSet]:
    """Train and held-out parts, split by frame (all views of a frame on one side)."""
    n_frames = int(data.frame_of.max()) + 1
    cut = int(np.rint(n_frames * (1.0 - val_share)))
    train = np.flatnonzero(data.frame_of < cut)
    val = np.flatnonzero(data.frame_of >= cut)
    return data.subset(train), data.subset(val)
