"""K-fold cross-validation of the joint refinement over the groups (issue 5).

Each fold is solved on the other K-1 folds of groups; the held-out stations' corners are then
predicted from their encoder readings alone, ``q = project(inv(X) @ inv(T_base_end(encoders))
@ T_base_board)``, which is how a calibration is used. The spread of X over the folds is
turned into a jackknife standard deviation of the full estimate,
``var = (K - 1) / K * sum_i (x_i - mean)^2`` (x_i the fold's X as a left perturbation of the
full solution: rotation vector in rad, end frame; translation mm), to set beside the
refinement's predicted sigma.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.refine import (
    CornerStation,
    JointPrior,
    RefineResult,
    predict_corners_px,
    refine_hand_eye,
    rotvec_of,
)
from mmv.errors import InputError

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
    used = {(s.group, s.station) for s in full.stations}
    kept = [s for s in stations if (s.group, s.station) in used]
    groups = sorted({s.group for s in kept})
    if not 2 <= k <= len(groups):
        raise InputError(f"--cross-validate {k}: needs 2 <= K <= the {len(groups)} groups "
                         "the refinement used")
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
    d = np.array([np.concatenate([rotvec_of(F.X[:3, :3] @ full.X[:3, :3].T),
                                  F.X[:3, 3] - full.X[:3, 3]]) for F in folds])
    jack = np.sqrt((k - 1) / k * np.sum((d - d.mean(axis=0)) ** 2, axis=0))
    return CrossValidation(tuple(folds), np.degrees(jack[:3]), jack[3:],
                           full.sigma_rotation_deg, full.sigma_translation_mm)
