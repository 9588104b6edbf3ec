"""K-fold cross-validation of the joint refinement over the groups.

Each fold is solved on the other K-1 folds of groups; the held-out stations' corners are then
predicted from their encoder readings alone, ``q = project(inv(X) @ inv(T_base_end(encoders))
@ T_base_board)``, which is how a calibration is used. The spread of X over the folds is
turned into a jackknife standard deviation of the full estimate,
``var = (K - 1) / K * sum_i (x_i - mean)^2`` (x_i the fold's X as a left perturbation of the
full solution: rotation vector in rad, end frame; translation mm), to set beside the
refinement's predicted sigma.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import rotvec_of
from mmv.errors import MmvError, ParameterError

if TYPE_CHECKING:
    # The refinement is a large import: imported where it is used, so that a
    # caller can load it while its corners are being detected (mmv.session).
    from mmv.calibration.results import RefineResult
    from mmv.calibration.stations import CornerStation, JointPrior

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Fold:
    """One fold: the groups held out, their corners' prediction RMS (px), and its X (4, 4)."""

    index: int
    held_out_groups: tuple[int, ...]
    prediction_rms_px: float
    n_corners: int
    X: Array


@dataclass(frozen=True)
class CrossValidation:
    """Every fold, and the jackknife sigma of X beside the refinement's predicted sigma.

    All sigma arrays are (3,), per axis: rotation in degrees (left perturbation, end frame),
    translation in mm.
    """

    folds: tuple[Fold, ...]
    jackknife_sigma_rotation_deg: Array
    jackknife_sigma_translation_mm: Array
    predicted_sigma_rotation_deg: Array
    predicted_sigma_translation_mm: Array


def cross_validate(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
                   k: int, full: RefineResult) -> CrossValidation:
    """K-fold cross-validation over the groups of ``stations``.

    Parameters
    ----------
    stations : the stations the full refinement was given.
    camera, prior : as for :func:`mmv.calibration.refine.refine_hand_eye`.
    k : number of folds, 2 <= k <= number of groups; groups go to folds round-robin.
    full : the refinement on all stations; its outlier rejections are honoured (a rejected
        station is neither trained on nor predicted).
    """
    from mmv.calibration.refine import predict_corners_px, refine_hand_eye

    used = {(s.group, s.station) for s in full.stations}
    kept = [s for s in stations if (s.group, s.station) in used]
    groups = sorted({s.group for s in kept})
    if not 2 <= k <= len(groups):
        raise ParameterError("k", k, f"cross-validation needs 2 <= k <= the {len(groups)} "
                             "groups the refinement used")
    folds = []
    for f in range(k):
        held = tuple(groups[f::k])
        train = [s for s in kept if s.group not in held]
        test = [s for s in kept if s.group in held]
        res = refine_hand_eye(train, camera, prior)
        r = np.concatenate([predict_corners_px(s, res.X, res.T_base_board, camera) - s.q_px
                            for s in test])
        folds.append(Fold(f, held, float(np.sqrt(np.mean(np.sum(r**2, axis=1)))), len(r),
                          res.X))
    rot_deg, trans_mm = jackknife_sigma([F.X for F in folds], full.X)
    return CrossValidation(tuple(folds), rot_deg, trans_mm,
                           full.sigma_rotation_deg, full.sigma_translation_mm)


def jackknife_sigma(fold_X: Sequence[Array], X_ref: Array) -> tuple[Array, Array]:
    """The jackknife standard deviation of X from its n leave-some-out solutions:
    ``var = (n - 1) / n * sum_i (x_i - mean)^2``, each ``x_i`` the fold's X as a left
    perturbation of ``X_ref`` (rotation vector, end frame; translation). Per axis: (3,)
    degrees and (3,) mm; NaN with fewer than two folds."""
    n = len(fold_X)
    if n < 2:
        return np.full(3, np.nan), np.full(3, np.nan)
    d = np.array([np.concatenate([rotvec_of(X[:3, :3] @ X_ref[:3, :3].T),
                                  X[:3, 3] - X_ref[:3, 3]]) for X in fold_X])
    jack = np.sqrt((n - 1) / n * np.sum((d - d.mean(axis=0)) ** 2, axis=0))
    return np.degrees(jack[:3]), jack[3:]


@dataclass(frozen=True)
class HeldOutStation:
    """One station predicted by a calibration solved without it.

    prediction_rms_px : RMS over its corners of predicted minus detected, pixels; NaN when
        the solve without it failed (``failure`` says why).
    """

    group: int
    station: int
    prediction_rms_px: float
    n_corners: int
    failure: str = ""
    X: Array | None = None  # the X solved without this station


@dataclass(frozen=True)
class LeaveOneOut:
    """Leave-one-station-out prediction: the accuracy figure where no truth exists.

    ``rms_px`` is over every held-out corner of the stations that could be predicted. The
    jackknife sigma of X (per axis, degrees and mm, NaN below two solves) is the spread of the
    solves without one station each, to set beside a method's own predicted sigma.
    """

    stations: tuple[HeldOutStation, ...]
    rms_px: float
    jackknife_sigma_rotation_deg: Array
    jackknife_sigma_translation_mm: Array


Solver = Callable[[list["CornerStation"]], tuple[Array, Array]]


def leave_one_station_out(stations: Sequence[CornerStation], camera: CameraModel,
                          solve: Solver) -> LeaveOneOut:
    """Each station's corners predicted from its end pose by X solved without it.

    Parameters
    ----------
    stations : every station with detected corners.
    camera : intrinsics with distortion.
    solve : (training stations) -> (X (4, 4) ``T_end_cam``, ``T_base_board`` (4, 4)); the
        board pose must come from the training stations too. An :class:`MmvError` it raises
        is recorded on the held-out station.

    Station j's prediction is ``project(inv(X) @ inv(T_base_end_j) @ T_base_board)``: how a
    calibration is used, so the RMS mixes the error of X, of the board pose and of the
    robot's reading at j.
    """
    out = []
    from mmv.calibration.refine import predict_corners_px

    squares = []
    for j, held in enumerate(stations):
        train = [s for i, s in enumerate(stations) if i != j]
        try:
            X, T_base_board = solve(train)
        except MmvError as e:
            out.append(HeldOutStation(held.group, held.station, float("nan"), len(held.q_px),
                                      str(e)))
            continue
        r = predict_corners_px(held, X, T_base_board, camera) - held.q_px
        sq = np.sum(r**2, axis=1)
        squares.append(sq)
        out.append(HeldOutStation(held.group, held.station, float(np.sqrt(np.mean(sq))),
                                  len(sq), X=X))
    rms = float(np.sqrt(np.mean(np.concatenate(squares)))) if squares else float("nan")
    solved = [h.X for h in out if h.X is not None]
    rot_deg, trans_mm = jackknife_sigma(solved, solved[0] if solved else np.eye(4))
    return LeaveOneOut(tuple(out), rms, rot_deg, trans_mm)
