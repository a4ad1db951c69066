"""The frame-index code: a strip of black and white cells outside the views, written by the simulated
camera and read back by the vision side, so that a frame's true capture time can be looked up.

Layout of ``bits`` cells between a white start cell and a black stop cell: the frame index (``bits - 8``
bits, most significant first) then an 8-bit check (the index's bytes summed, xor 0xA5), so a frame
damaged in the strip decodes to ``None`` rather than to a wrong index.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np

from vision.calib import FrameCode


def _check(index: int, nbytes: int) -> int:
    return (sum(index.to_bytes(nbytes, "big")) & 0xFF) ^ 0xA5


def _cells(code: FrameCode) -> tuple[np.ndarray, int, int, int]:
    x, y, w, h = code.region
    n = code.bits + 2
    edges = x + np.round(np.linspace(0, w, n + 1)).astype(int)
    return edges, y, h, n


def draw_frame_code(img: np.ndarray, code: FrameCode, index: int) -> None:
    """Write ``index`` (modulo 2**(bits-8)) into ``img`` (H, W, 3) in place."""
    nb = code.bits - 8
    index %= 1 << nb
    value = (index << 8) | _check(index, (nb + 7) // 8)
    bits = [1] + [(value >> (code.bits - 1 - k)) & 1 for k in range(code.bits)] + [0]
    edges, y, h, n = _cells(code)
    for k in range(n):
        col = (255, 255, 255) if bits[k] else (0, 0, 0)
        cv2.rectangle(img, (int(edges[k]), y), (int(edges[k + 1]) - 1, y + h - 1), col, -1)


def read_frame_code(img: np.ndarray, code: FrameCode) -> int | None:
    """The frame index written in ``img``, or ``None`` when the strip does not hold a valid code."""
    edges, y, h, _n = _cells(code)
    if img.ndim != 3 or img.shape[0] < y + h or img.shape[1] < int(edges[-1]):
        return None
    grey = img[y + h // 4 : y + h - h // 4].mean(axis=(0, 2))  # (W,) column means over the strip's core
    levels = np.array(
        [
            grey[int(a) + (int(b) - int(a)) // 4 : int(b) - (int(b) - int(a)) // 4].mean()
            for a, b in itertools.pairwise(edges)
        ]
    )
    white, black = levels[0], levels[-1]
    if white - black < 60:
        return None
    bits = (levels[1:-1] > 0.5 * (white + black)).astype(int)
    value = 0
    for b in bits:
        value = (value << 1) | int(b)
    index, check = value >> 8, value & 0xFF
    nb = code.bits - 8
    if check != _check(index, (nb + 7) // 8):
        return None
    return index
