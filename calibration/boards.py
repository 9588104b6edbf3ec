"""Calibration boards: where each corner id sits on the board (docs/formats.md, "Boards").

Two kinds, one record:

- a chessboard of ``inner_corners = (cols, rows)``: corner id ``i`` is the board point
  ``(i % cols, i // cols) * square_mm`` (origin at the first inner corner);
- a ChArUco board in OpenCV's layout (``cv2.aruco.CharucoBoard``, not the legacy pattern) of
  ``squares = (squares_x, squares_y)``: its ``(squares_x - 1) x (squares_y - 1)`` inner corners
  carry OpenCV's ids, row-major, and id ``i`` is ``((i % cols) + 1, (i // cols) + 1) *
  square_mm`` (origin at the board's outer corner, as ``getChessboardCorners`` gives it).

Either way the ids run row-major over a ``cols x rows`` grid, so grid neighbours (for the
paper's M metric) are found the same way. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.errors import InputError

Array = NDArray[np.float64]

BOARD_TYPES = ("chessboard", "charuco")
# OpenCV's predefined ArUco dictionaries a ChArUco board may name (cv2.aruco.DICT_*).
ARUCO_DICTIONARIES = tuple(
    f"DICT_{bits}X{bits}_{n}" for bits in (4, 5, 6, 7) for n in (50, 100, 250, 1000)
) + ("DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10",
     "DICT_APRILTAG_36h11", "DICT_ARUCO_MIP_36h12")


@dataclass(frozen=True)
class Board:
    """A calibration board.

    Attributes
    ----------
    inner_corners : (cols, rows) of the inner-corner grid; for ChArUco (squares_x - 1,
        squares_y - 1).
    square_mm : side of one square, mm.
    type : "chessboard" or "charuco".
    marker_mm : ChArUco only: side of one ArUco marker, mm.
    dictionary : ChArUco only: OpenCV's predefined dictionary name, e.g. "DICT_5X5_100".
    """

    inner_corners: tuple[int, int]
    square_mm: float
    type: str = "chessboard"
    marker_mm: float | None = None
    dictionary: str | None = None

    def __post_init__(self) -> None:
        cols, rows = self.inner_corners
        if self.type not in BOARD_TYPES:
            raise InputError(f"board.type: {self.type!r} is not one of {', '.join(BOARD_TYPES)}")
        if min(cols, rows) < 2:
            raise InputError("board: the grid needs at least 2x2 inner corners")
        if not self.square_mm > 0:
            raise InputError("board.square_mm: must be a positive number")
        if self.type == "charuco":
            if self.marker_mm is None or not 0 < self.marker_mm < self.square_mm:
                raise InputError("board.marker_mm: must be positive and smaller than "
                                 "board.square_mm")
            if self.dictionary not in ARUCO_DICTIONARIES:
                raise InputError(f"board.dictionary: {self.dictionary!r} is not one of "
                                 "OpenCV's predefined dictionaries "
                                 f"({', '.join(ARUCO_DICTIONARIES)})")
            if (cols + 1) * (rows + 1) // 2 > _dictionary_size(self.dictionary):
                raise InputError(f"board.squares: {cols + 1}x{rows + 1} squares need "
                                 f"{(cols + 1) * (rows + 1) // 2} markers, more than "
                                 f"{self.dictionary} holds")
        elif self.marker_mm is not None or self.dictionary is not None:
            raise InputError("board: marker_mm and dictionary belong to ChArUco boards "
                             "(\"type\": \"charuco\")")

    @classmethod
    def charuco(cls, squares: tuple[int, int], square_mm: float, marker_mm: float,
                dictionary: str) -> Board:
        """A ChArUco board of ``squares = (squares_x, squares_y)``."""
        sx, sy = squares
        if min(sx, sy) < 3:
            raise InputError("board.squares: a ChArUco board needs at least 3x3 squares")
        return cls((sx - 1, sy - 1), square_mm, "charuco", marker_mm, dictionary)

    @property
    def squares(self) -> tuple[int, int]:
        """(squares_x, squares_y): the chessboard's squares, inner corners plus one."""
        return self.inner_corners[0] + 1, self.inner_corners[1] + 1

    @property
    def n_corners(self) -> int:
        """Inner corners in all."""
        return self.inner_corners[0] * self.inner_corners[1]

    @property
    def symmetric(self) -> bool:
        """Whether the pattern alone cannot fix a chessboard view's corner order.

        A chessboard with one odd and one even count has corner squares of two colours, so
        its colour pattern tells its corner 0 from the others; with two even counts, two odd
        counts or a square grid, a half (or quarter) turn maps the pattern onto itself.
        ChArUco corners carry their ids, so a ChArUco board is never symmetric.
        """
        cols, rows = self.inner_corners
        return self.type == "chessboard" and (cols == rows or (cols + rows) % 2 == 0)

    def corners_mm(self, ids: NDArray[np.int64] | None = None) -> Array:
        """(N, 3) board points of corner ``ids`` (all corners, id order, when None), mm."""
        cols, rows = self.inner_corners
        idx = np.arange(cols * rows) if ids is None else np.asarray(ids, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= cols * rows):
            raise InputError(f"board: corner ids must be in 0..{cols * rows - 1}")
        offset = 1.0 if self.type == "charuco" else 0.0
        return np.stack([(idx % cols + offset) * self.square_mm,
                         (idx // cols + offset) * self.square_mm,
                         np.zeros(idx.size)], axis=1)

    def json(self) -> dict:
        """The dataset's ``board`` object (docs/formats.md)."""
        if self.type == "charuco":
            return {"type": "charuco", "squares": list(self.squares),
                    "square_mm": self.square_mm, "marker_mm": self.marker_mm,
                    "dictionary": self.dictionary}
        return {"inner_corners": list(self.inner_corners), "square_mm": self.square_mm}

    def describe(self) -> str:
        """e.g. "9x6 chessboard, 26.2 mm squares" or "ChArUco 5x7 squares, DICT_5X5_100"."""
        if self.type == "charuco":
            sx, sy = self.squares
            return (f"ChArUco {sx}x{sy} squares of {self.square_mm:g} mm, markers "
                    f"{self.marker_mm:g} mm, {self.dictionary}")
        c, r = self.inner_corners
        return f"{c}x{r} chessboard, {self.square_mm:g} mm squares"


def _dictionary_size(name: str) -> int:
    if name.startswith("DICT_") and name.split("_")[-1].isdigit() and "X" in name:
        return int(name.split("_")[-1])
    return {"DICT_ARUCO_ORIGINAL": 1024, "DICT_APRILTAG_16h5": 30, "DICT_APRILTAG_25h9": 35,
            "DICT_APRILTAG_36h10": 2320, "DICT_APRILTAG_36h11": 587,
            "DICT_ARUCO_MIP_36h12": 250}[name]


def opencv_charuco_board(board: Board):
    """The ``cv2.aruco.CharucoBoard`` of a ChArUco :class:`Board` (OpenCV's layout, mm)."""
    import cv2

    if board.type != "charuco":
        raise InputError(f"board: {board.describe()} is not a ChArUco board")
    assert board.dictionary is not None and board.marker_mm is not None  # a ChArUco Board's
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    cv_board = cv2.aruco.CharucoBoard(board.squares, board.square_mm, board.marker_mm,
                                      dictionary)
    cv_board.setLegacyPattern(False)
    return cv_board
