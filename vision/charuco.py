"""The ChArUco calibration board of the rig: one definition that the simulated camera films
(:mod:`sim.board_render`) and the calibration detects (OpenCV's ``cv2.aruco.CharucoBoard``).

The board frame is OpenCV's: origin at the outer corner of the first square (the top-left of the printed
image), x along the columns of squares, y along the rows, z out of the back of the board (so the printed
side faces −z), millimetres. A chessboard corner ``k`` lies at ``board.getChessboardCorners()[k]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: The rig's board: 7 × 5 squares of 16 mm with 12 mm ArUco markers of the 4×4 dictionary (112 × 80 mm
#: printed; a white margin of :data:`MARGIN_MM` around it). It fits a view of the simulated rig (about
#: 200 mm across) at an angle, and a marker cell is 3 px or more at 0.48 mm/px.
SQUARES = (7, 5)
SQUARE_MM = 16.0
MARKER_MM = 12.0
DICTIONARY = cv2.aruco.DICT_4X4_50
#: The white quiet zone around the squares (mm): ArUco's detector needs a light border outside the
#: outermost black squares.
MARGIN_MM = 8.0


@dataclass(frozen=True)
class BoardSpec:
    """A board's description in numbers: squares (columns, rows), square and marker size mm, the ArUco
    dictionary (a ``cv2.aruco.DICT_*`` constant) and the white margin mm."""

    squares: tuple[int, int] = SQUARES
    square_mm: float = SQUARE_MM
    marker_mm: float = MARKER_MM
    dictionary: int = DICTIONARY
    margin_mm: float = MARGIN_MM

    @property
    def size_mm(self) -> tuple[float, float]:
        """The squares' extent (width, height) mm, margin excluded."""
        return self.squares[0] * self.square_mm, self.squares[1] * self.square_mm

    def board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board, in millimetres."""
        d = cv2.aruco.getPredefinedDictionary(self.dictionary)
        return cv2.aruco.CharucoBoard(self.squares, self.square_mm, self.marker_mm, d)


def default_board() -> cv2.aruco.CharucoBoard:
    """The rig's ChArUco board (:data:`SQUARES`, :data:`SQUARE_MM`, :data:`MARKER_MM`, :data:`DICTIONARY`)."""
    return BoardSpec().board()


def board_texture(
    board: cv2.aruco.CharucoBoard, px_per_mm: float, margin_mm: float = MARGIN_MM, oversample: int = 4
) -> tuple[np.ndarray, np.ndarray, float]:
    """The printed board as a grey image (h, w) uint8 at about ``px_per_mm``, with a white margin of
    ``margin_mm`` on every side, and its exact scale (px per mm) and origin: board point ``(X, Y)`` mm lies
    at pixel ``(X, Y)·scale + origin`` (continuous, pixel centres at integers). Drawn ``oversample`` times
    finer and area-averaged down, so edges are anti-aliased."""
    cols, rows = board.getChessboardSize()
    square = float(board.getSquareLength())
    n = max(1, round(square * px_per_mm))  # whole pixels per square, so squares stay aligned
    m = max(1, round(margin_mm * px_per_mm))
    k = oversample
    inner = board.generateImage((cols * n * k, rows * n * k), marginSize=0, borderBits=1)
    fine = cv2.copyMakeBorder(inner, m * k, m * k, m * k, m * k, cv2.BORDER_CONSTANT, value=255)
    image = cv2.resize(fine, (fine.shape[1] // k, fine.shape[0] // k), interpolation=cv2.INTER_AREA)
    scale = n / square
    return image, np.array([m - 0.5, m - 0.5]), scale


__all__ = [
    "DICTIONARY",
    "MARGIN_MM",
    "MARKER_MM",
    "SQUARES",
    "SQUARE_MM",
    "BoardSpec",
    "board_texture",
    "default_board",
]
