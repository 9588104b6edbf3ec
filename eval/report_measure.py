"""The report's measurement (paper Table 2): every measure triple, detected once,
triangulated with every method's X (docs/method.md, "Measuring"), and checked against the
simulator's true corners when ``truth.json`` has them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.dataset import Dataset
from mmv.errors import InputError, MmvError

if TYPE_CHECKING:
    from mmv.eval.report import MethodOutcome

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MeasureOutcome:
    """One measure triple triangulated with one method's X.

    ``truth_rms_mm`` is the RMS distance of the corners to the simulator's true corners
    (``truth.json``), NaN when there is no truth.
    """

    method: str
    triple: int
    measurement: object | None  # mmv.measure.BoardMeasurement
    failure: str
    truth_rms_mm: float


def measure_all(outcomes: Sequence[MethodOutcome], measure_obs: tuple, camera: CameraModel,
                dataset: Dataset, truth_corners_mm: Array | None) -> list[MeasureOutcome]:
    """Triangulate every measure triple with every successful method (detected once)."""
    from mmv.measure import common_corners, measure_triple

    out = []
    for oc in outcomes:
        if not oc.ok:
            continue
        for ti, obs in enumerate(measure_obs):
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
                d = np.linalg.norm(m.points_base_mm - truth_corners_mm[m.ids], axis=1)
                err = float(np.sqrt(np.nanmean(d**2)))
            out.append(MeasureOutcome(oc.method, ti, m, "", err))
    return out


def measure_methods(outcomes: Sequence[MethodOutcome], chosen_method: str, dataset: Dataset,
                    camera: CameraModel, timings, detector: str, workers: int,
                    truth_corners_mm: Array | None) -> list[MeasureOutcome]:
    """Detect the dataset's measure triples and triangulate them with every method.

    A measure set whose boards are never found is a result of the report (one failed row,
    under ``chosen_method``), not a reason to lose the calibration pages.
    """
    from mmv.pipeline import observe

    try:
        measure_obs = observe(dataset.measure, dataset, camera, timings, detector, workers)
    except InputError as e:
        return [MeasureOutcome(chosen_method, -1, None, str(e), float("nan"))]
    return measure_all(outcomes, measure_obs, camera, dataset, truth_corners_mm)
