"""Checkerboard corner detection with sub-pixel refinement and a canonical corner order.

OpenCV may return the corners of one board starting at any of its corners (and, for square
boards, with rows and columns swapped), so the order can differ between two images of the same
board. :func:`canonical_order` fixes it from the image geometry: corner 0 is the one nearest the
image's top-left and the first row runs towards +u. That holds for every station of a pan/tilt
session, whose views roll far less than 45 degrees between each other.
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.errors import InputError

Array = NDArray[np.float64]

DETECTORS = ("sb", "classic")


@dataclass(frozen=True)
class CornerDetection:
    """The result of looking for the board in one image.

    Attributes
    ----------
    found : whether the whole board was found.
    q_px : (N, 2) corners in canonical row-major order, pixels; None when not found.
    reason : why not found ("" when found).
    """

    found: bool
    q_px: Array | None
    reason: str = ""


def grid_symmetries(inner_corners: tuple[int, int]) -> list[NDArray[np.int64]]:
    """Index permutations that map a row-major grid onto itself (4, or 8 for square grids)."""
    cols, rows = inner_corners
    idx = np.arange(cols * rows).reshape(rows, cols)
    grids = [idx, idx[:, ::-1], idx[::-1, :], idx[::-1, ::-1]]
    if cols == rows:
        grids += [g.T for g in grids]
    return [g.ravel() for g in grids]


def canonical_order(q_px: Array, inner_corners: tuple[int, int]) -> Array:
    """Reorder (N, 2) row-major corners so that rows run towards +u and columns towards +v.

    Among the grid's symmetries, picks the one whose mean row direction and mean column
    direction best align with the image axes u and v.
    """
    cols, rows = inner_corners
    q = np.asarray(q_px, dtype=float).reshape(-1, 2)
    best, best_score = q, -np.inf
    for perm in grid_symmetries(inner_corners):
        g = q[perm].reshape(rows, cols, 2)
        along_row = g[:, -1] - g[:, 0]
        along_col = g[-1, :] - g[0, :]
        x_dir = along_row.sum(axis=0)
        y_dir = along_col.sum(axis=0)
        score = x_dir[0] / np.linalg.norm(x_dir) + y_dir[1] / np.linalg.norm(y_dir)
        if score > best_score + 1e-12:
            best, best_score = q[perm], score
    return best


def _detect_sb_in_window(grey: NDArray[np.uint8], size: tuple[int, int]) -> Array | None:
    """The sector-based detector on a window around the board, or None.

    The classic detector finds the board in milliseconds; the sector-based one, which is the
    more accurate, then only searches a window of the board plus 1.6 squares. On the reference
    platform's 720x576 images this is five times faster than searching the whole image, for
    the same corners (eval/bench_detection.py).
    """
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | \
        cv2.CALIB_CB_FAST_CHECK
    found, rough = cv2.findChessboardCorners(grey, size, flags=flags)
    if not found:
        return None
    rough = rough.reshape(size[1], size[0], 2)
    square_px = max(np.median(np.linalg.norm(np.diff(rough, axis=0), axis=2)),
                    np.median(np.linalg.norm(np.diff(rough, axis=1), axis=2)))
    pad = int(1.6 * square_px) + 4
    h, w = grey.shape
    u0, v0 = np.maximum(np.floor(rough.reshape(-1, 2).min(axis=0)).astype(int) - pad, 0)
    u1, v1 = np.minimum(np.ceil(rough.reshape(-1, 2).max(axis=0)).astype(int) + pad + 1,
                        [w, h])
    window = np.ascontiguousarray(grey[v0:v1, u0:u1])
    found, corners = cv2.findChessboardCornersSB(window, size, flags=cv2.CALIB_CB_ACCURACY)
    if not found:
        return None
    return corners.reshape(-1, 2).astype(float) + [u0, v0]


def detect_corners(
    image: NDArray[np.uint8], inner_corners: tuple[int, int], detector: str = "sb"
) -> CornerDetection:
    """Find the board's inner corners in an 8-bit image.

    Parameters
    ----------
    image : (H, W) grey or (H, W, 3) BGR 8-bit image.
    inner_corners : (columns, rows) of inner corners, OpenCV's patternSize.
    detector : "sb" (``cv2.findChessboardCornersSB``, sector-based, with its own sub-pixel
        accuracy) or "classic" (``cv2.findChessboardCorners`` then ``cv2.cornerSubPix``).

    Returns
    -------
    A :class:`CornerDetection`; a board not found is a result, not an error.
    """
    if detector not in DETECTORS:
        raise InputError(f"unknown corner detector {detector!r}; choose from {DETECTORS}")
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    size = (int(inner_corners[0]), int(inner_corners[1]))
    if detector == "sb":
        corners = _detect_sb_in_window(grey, size)
        found = corners is not None
        if not found:
            flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
            found, corners = cv2.findChessboardCornersSB(grey, size, flags=flags)
    else:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(grey, size, flags=flags)
        if found:
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
            corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria)
    if not found or corners is None:
        return CornerDetection(False, None, f"board of {size[0]}x{size[1]} inner corners "
                                            "not found")
    q = canonical_order(corners.reshape(-1, 2).astype(float), size)
    return CornerDetection(True, q)
