"""Is the board the dataset names the board in the images? Two signs that it is not.

- It is found in under a third of the images: most often ``inner_corners`` counts squares
  (a board of 10x7 squares has 9x6 inner corners), or the board's type or markers are wrong.
- Its PnP distances are implausible: PnP scales the board pose with ``square_mm``, so a
  square given in metres (0.025 for 25 mm) puts the board 1000x too near, under a
  millimetre from the camera. The views still agree with each other, so nothing else
  notices, but X's translation comes out in the wrong unit.

Each sign is a warning, in words that name the board and the likely fix; the pipeline goes
on (a board not found is a result, docs/formats.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mmv.calibration.boards import Board

# A board found in fewer than this share of the images is named.
MIN_FOUND_SHARE = 1.0 / 3.0
# Camera-to-board distances (median over the views) a hand-eye rig can have, mm: outside, the
# square size is most likely in another unit.
PLAUSIBLE_DISTANCE_MM = (50.0, 20000.0)
# The units a square may have been typed in by mistake, as millimetres per unit, with the
# distance each would move the board into.
_UNIT_SLIPS = ((1000.0, "metres"), (25.4, "inches"), (10.0, "centimetres"),
               (0.001, "micrometres"))


def board_warnings(board: Board, n_images: int, distances_mm: Sequence[float]) -> list[str]:
    """Warnings about the board's size, in words.

    Parameters
    ----------
    board : the dataset's board.
    n_images : station images searched for it.
    distances_mm : (F,) camera-to-board distance ``|t_cam_board|`` of each view where the
        board was found (PnP with ``board.square_mm``), mm.
    """
    out = []
    n_found = len(distances_mm)
    if n_images >= 3 and n_found < MIN_FOUND_SHARE * n_images:
        if board.type == "charuco":
            fix = ("check board.squares (squares, not inner corners), marker_mm and "
                   "dictionary against the printed board")
        else:
            c, r = board.inner_corners
            fix = (f"check board.inner_corners: it counts inner corners, not squares (a board "
                   f"of {c + 1}x{r + 1} squares has {c}x{r} inner corners), or the board's "
                   "type")
        out.append(f"board: the {board.describe()} was found in only {n_found} of "
                   f"{n_images} images; {fix}")
    if n_found:
        median = float(np.median(distances_mm))
        low, high = PLAUSIBLE_DISTANCE_MM
        if not low <= median <= high:
            out.append(f"board.square_mm: {board.square_mm:g} puts the board {_length(median)} "
                       f"from the camera (median over {n_found} views), implausible for a "
                       f"hand-eye rig; square_mm is in millimetres{_slip(board, median)}")
    return out


def _slip(board: Board, median_mm: float) -> str:
    """The unit the square was most likely given in, and the square_mm that fixes it."""
    low, high = PLAUSIBLE_DISTANCE_MM
    for mm_per_unit, unit in _UNIT_SLIPS:
        if low <= median_mm * mm_per_unit <= high:
            return (f": if {board.square_mm:g} was in {unit}, square_mm "
                    f"{board.square_mm * mm_per_unit:g} puts it at "
                    f"{_length(median_mm * mm_per_unit)}")
    return ""


def _length(mm: float) -> str:
    return f"{mm / 1000:.2f} m" if mm >= 1000 else f"{mm:.3g} mm"
