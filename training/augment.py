"""Domain randomisation of rendered view crops: what a real tank does to the picture, drawn wide.

The renderer's own realism (:class:`sim.render.Realism`) covers one range of each effect; training
draws every effect from a wider range, per crop, and adds what the renderer lacks (other backgrounds,
colour casts beyond a gain, gamma), so that the models do not learn one tank. The order follows a
camera: scene (background, bubbles) → water (colour cast, turbidity) → optics (blur) → sensor (noise).
"""

from __future__ import annotations

import cv2
import numpy as np

from sim.render import LABEL_BACKGROUND

_WATER_BGR = np.array([118.0, 104.0, 52.0])


def random_background(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A tank background (h, w, 3) uint8: a graded colour, tile lines at a random pitch, blotches."""
    base = _WATER_BGR + rng.uniform(-60.0, 60.0, 3) if rng.random() < 0.7 else rng.uniform(20.0, 200.0, 3)
    a, b = rng.uniform(0.75, 1.2, 2)
    grad = np.linspace(a, b, h)[:, None, None] if rng.random() < 0.5 else np.linspace(a, b, w)[None, :, None]
    img = np.broadcast_to(base[None, None, :] * grad, (h, w, 3)).copy()
    if rng.random() < 0.6:
        step = int(rng.integers(12, 80))
        dim = rng.uniform(0.85, 0.97)
        img[::step] *= dim
        img[:, ::step] *= dim
    if rng.random() < 0.5:  # low-frequency blotches (dirt, caustics)
        small = rng.normal(0.0, rng.uniform(5.0, 25.0), (max(2, h // 40), max(2, w // 40), 3))
        img += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(img, 0, 255).astype(np.uint8)


def augment(
    crop: np.ndarray, labels: np.ndarray, rng: np.random.Generator, strength: float = 1.0
) -> np.ndarray:
    """A randomised copy of a clean view crop (h, w, 3) uint8 BGR; ``labels`` (h, w) its label image.

    ``strength`` scales every effect's range (1: up to beyond the renderer's ``Realism.noisy``).
    """
    img = crop.astype(np.float32)
    h, w = labels.shape
    s = strength
    if rng.random() < 0.4:
        bg = labels == LABEL_BACKGROUND
        img[bg] = random_background(rng, h, w)[bg]
    for _ in range(int(rng.integers(0, int(1 + 25 * s)))):
        c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
        r = int(rng.uniform(2, 9))
        cv2.circle(img, c, r, tuple(float(v) for v in rng.uniform(200, 255, 3)), 1, cv2.LINE_AA)
        cv2.circle(img, (c[0] - r // 3, c[1] - r // 3), max(1, r // 3), (250.0, 250.0, 245.0), -1)
    gain = 1.0 + rng.uniform(-0.35, 0.35) * s + rng.uniform(-0.12, 0.12, 3) * s
    off = rng.uniform(-35.0, 35.0, 3) * s
    img = img * gain[None, None, :] + off[None, None, :]
    turb = rng.uniform(0.0, 0.55) * s
    if turb > 0:
        haze = _WATER_BGR + rng.uniform(-30.0, 30.0, 3)
        img = img * (1.0 - turb) + haze[None, None, :] * turb
    if rng.random() < 0.3:
        g = rng.uniform(0.7, 1.4)
        img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** g
    sigma = rng.uniform(0.0, 1.8) * s
    if sigma > 0.2:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    noise = rng.uniform(0.0, 10.0) * s
    if noise > 0:
        img += rng.normal(0.0, noise, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)
