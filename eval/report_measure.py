"""The report's measurement (paper Table 2): every measure triple, detected once,
triangulated with every method's X (docs/method.md, "Measuring"), and checked against the
simulator's true corners when ``truth.json`` has them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.errors import InputError, MmvError
from mmv.eval.report_data import MeasureOutcome, MethodOutcome
from mmv.formats.dataset import Dataset

Array = NDArray[np.float64]


def measure_all(outcomes: Sequence[MethodOutcome], measure_obs: tuple, camera: CameraModel,
                dataset: Dataset, truth_corners_mm: Array | None,
                views: dict | None = None) -> list[MeasureOutcome]:
    """Triangulate every measure triple with every successful method (detected once);
    ``views`` maps a method to its own observations of the triples (a calibration file's
    through its calibrated head), else ``measure_obs``."""
    from mmv.calibration.measurement import measure_triple
    from mmv.measure import common_corners

    out = []
    for oc in outcomes:
        if not oc.ok:
            continue
        for ti, obs in enumerate((views or {}).get(oc.method, measure_obs)):
            found = [o for o in obs if o.q_px is not None]
            if len(found) < 2:
                reasons = "; ".join(o.failure or "no corners (board_pose station)"
                                    for o in obs if o.q_px is None)
                out.append(MeasureOutcome(oc.method, ti, None,
                                          f"board found in fewer than two views: {reasons}",
                                          float("nan")))
                continue
            ids, found = common_corners(found)
            try:
                m = measure_triple([o.q_px for o in found], [o.T_base_end for o in found],
                                   oc.X, camera, dataset.board, ids=ids)
            except MmvError as e:
                out.append(MeasureOutcome(oc.method, ti, None, str(e), float("nan")))
                continue
            err = float("nan")
            if truth_corners_mm is not None and \
                    truth_corners_mm.shape == (dataset.board.n_corners, 3):
                err = truth_rms_mm(m.points_base_mm, m.ids, truth_corners_mm, dataset.board)
            out.append(MeasureOutcome(oc.method, ti, m, "", err))
    return out


def symmetries(board: Board) -> list[NDArray[np.int64]]:
    """The corner relabellings under which a chessboard's pattern maps onto itself: the
    identity, a half turn for a symmetric board, and the quarter turns of a square one
    (``perm[i]`` is the id corner ``i`` has after the turn; docs/formats.md, "Boards")."""
    cols, rows = board.inner_corners
    c, r = (a.ravel() for a in np.meshgrid(np.arange(cols), np.arange(rows)))
    out = [r * cols + c]
    if board.symmetric:
        out.append((rows - 1 - r) * cols + (cols - 1 - c))
        if cols == rows:
            out += [c * cols + (cols - 1 - r), (cols - 1 - c) * cols + r]
    return out


def truth_rms_mm(points_mm: Array, ids: NDArray[np.int64] | None, truth_mm: Array,
                 board: Board) -> float:
    """RMS distance (mm) of measured corners ``ids`` (N, 3; None: every corner in id order)
    to the true corners (M, 3).

    A triple's views fix a symmetric board's corner order among themselves only: measured on
    their own, they may label the board turned by half from the order the truth uses. The
    board's geometry is the same under either, so the smallest RMS over its relabellings
    (:func:`symmetries`) is the measurement's error.
    """
    ids = np.arange(len(points_mm)) if ids is None else ids
    errors = [float(np.sqrt(np.nanmean(np.sum((points_mm - truth_mm[perm[ids]]) ** 2, axis=1))))
              for perm in symmetries(board)]
    return min(errors)


def measure_methods(outcomes: Sequence[MethodOutcome], chosen_method: str, dataset: Dataset,
                    camera: CameraModel, timings, detector: str, workers: int,
                    truth_corners_mm: Array | None,
                    through: Callable[[tuple], tuple] | None = None) -> list[MeasureOutcome]:
    """Detect the dataset's measure triples and triangulate them with every method.

    A measure set whose boards are never found is a result of the report (one failed row,
    under ``chosen_method``), not a reason to lose the calibration pages. ``through`` gives
    ``chosen_method``'s own observations of them (a calibration file's calibrated head).
    """
    from mmv.pipeline import observe

    try:
        measure_obs = observe(dataset.measure, dataset, camera, timings, detector, workers)
    except InputError as e:
        return [MeasureOutcome(chosen_method, -1, None, str(e), float("nan"))]
    views = None if through is None else {chosen_method: through(measure_obs)}
    return measure_all(outcomes, measure_obs, camera, dataset, truth_corners_mm, views)
