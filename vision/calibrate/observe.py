"""The board's chessboard corners in every view of a composite frame.

Each view is cut from the composite frame at its ``region`` and its mirror undone (``flip``,
docs/files/calib.md), so the board reads as printed and OpenCV's ``CharucoDetector`` finds it; its corners
come out in flipped-view pixels (continuous, pixel centres at integers), the pixels the view's camera model
projects to.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vision.view_region import ViewRegion

#: A view's detection is kept with at least this many corners: PnP on a plane needs 4, and fewer than 6
#: seen corners pin the board's tilt poorly.
MIN_CORNERS = 6


@dataclass(frozen=True)
class BoardObservation:
    """The board seen in one view of one frame: chessboard corner ``ids`` (n,) int and their pixels ``uv``
    (n, 2) in the flipped view."""

    frame: int
    view: str
    ids: np.ndarray
    uv: np.ndarray


class BoardFinder:
    """Finds one ChArUco board in the views of composite frames (BGR or grey, (H, W[, 3]) uint8)."""

    def __init__(self, board: cv2.aruco.CharucoBoard, min_corners: int = MIN_CORNERS) -> None:
        self.board = board
        self.min_corners = min_corners
        self._detector = cv2.aruco.CharucoDetector(board)

    def find(self, frame: np.ndarray, views: dict[str, ViewRegion], index: int) -> list[BoardObservation]:
        """The board in every view of ``frame`` (frame number ``index``) where it shows enough corners."""
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
        out = []
        for name, view in views.items():
            # the flip is a strided view: the detector needs its own contiguous copy
            image = np.ascontiguousarray(view.crop(grey))
            corners, ids, _, _ = self._detector.detectBoard(image)
            if ids is None or len(ids) < self.min_corners:
                continue
            out.append(
                BoardObservation(index, name, ids.ravel().astype(int), corners.reshape(-1, 2).astype(float))
            )
        return out


__all__ = ["MIN_CORNERS", "BoardFinder", "BoardObservation"]
