"""Where a view lies in the composite camera frame, and its mirror: what every camera model of a view shares.

A view is the rectangle ``region = (x, y, w, h)`` px of the composite frame, read after undoing its mirror
(``flip``: ``none``, ``horizontal``, ``vertical``, ``both``). The view's own pixels ("flipped-view pixels") are
continuous with pixel centres at integers (docs/files/calib.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewRegion:
    """A view's name, its region (x, y, w, h) px in the composite frame, and the flip that undoes its mirror."""

    name: str
    region: tuple[int, int, int, int]
    flip: str

    @property
    def size(self) -> tuple[int, int]:
        """(w, h) px."""
        return self.region[2], self.region[3]

    def to_composite(self, uv: np.ndarray) -> np.ndarray:
        """Composite-frame pixels (..., 2) of flipped-view pixels (..., 2): the mirror applied again."""
        uv = np.array(uv, dtype=float, copy=True)
        x, y, w, h = self.region
        if self.flip in ("horizontal", "both"):
            uv[..., 0] = (w - 1) - uv[..., 0]
        if self.flip in ("vertical", "both"):
            uv[..., 1] = (h - 1) - uv[..., 1]
        uv[..., 0] += x
        uv[..., 1] += y
        return uv

    def from_composite(self, xy: np.ndarray) -> np.ndarray:
        """Flipped-view pixels (..., 2) of composite-frame pixels (..., 2)."""
        xy = np.array(xy, dtype=float, copy=True)
        x, y, w, h = self.region
        xy[..., 0] -= x
        xy[..., 1] -= y
        if self.flip in ("horizontal", "both"):
            xy[..., 0] = (w - 1) - xy[..., 0]
        if self.flip in ("vertical", "both"):
            xy[..., 1] = (h - 1) - xy[..., 1]
        return xy

    def crop(self, frame: np.ndarray) -> np.ndarray:
        """The view (h, w, ...) cut from a composite frame with its mirror undone (a view, not a copy)."""
        x, y, w, h = self.region
        out = frame[y : y + h, x : x + w]
        if self.flip in ("horizontal", "both"):
            out = out[:, ::-1]
        if self.flip in ("vertical", "both"):
            out = out[::-1]
        return out


__all__ = ["ViewRegion"]
