"""The Cramér-Rao bound of the hand-eye transform for a capture session.

The bound is the X block of the inverse Fisher information of the MAP problem that
:mod:`mmv.calibration.refine` solves, evaluated at the TRUE parameters: with residuals whitened
by the true corner noise and the joint-angle priors, ``F = J^T J`` (the priors' rows make it the
Bayesian information of Van Trees), and ``cov(X) >= inv(F)[:6, :6]`` in the refinement's
parametrisation (rotation vector perturbation on the left, end frame, rad; translation mm).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.map_problem import MapProblem
from mmv.calibration.stations import CornerStation, JointPrior

Array = NDArray[np.float64]


@dataclass(frozen=True)
class HandEyeBound:
    """The bound: covariance (6, 6) [rad, mm] and its rms figures.

    rotation_rms_deg : ``sqrt(trace)`` of the rotation block, degrees (the bound on the rms
        rotation error angle).
    translation_rms_mm : ``sqrt(trace)`` of the translation block, mm.
    """

    covariance: Array
    rotation_rms_deg: float
    translation_rms_mm: float


def hand_eye_crb(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
                 X: Array, T_base_board: Array, T_base_end_true: Sequence[Array],
                 corner_sigma_px: float) -> HandEyeBound:
    """The Cramér-Rao bound on X for these stations (their corners' ``p_board_mm``; the
    observed pixels do not enter the information).

    Parameters
    ----------
    stations : the session's stations, as the refinement would see them.
    camera : intrinsics with distortion.
    prior : the joint-angle prior the refinement uses.
    X, T_base_board : (4, 4) true hand-eye and board pose.
    T_base_end_true : per station (4, 4), the true end pose.
    corner_sigma_px : the true corner noise.
    """
    problem = MapProblem(stations, camera, prior, X, T_base_board)
    z = problem.z_from(X, T_base_board, T_base_end_true)
    _, J = problem.evaluate(z, corner_sigma_px)
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    C = ((Vt.T / s**2) @ Vt)[:6, :6]
    return HandEyeBound(C, float(np.degrees(np.sqrt(np.trace(C[:3, :3])))),
                        float(np.sqrt(np.trace(C[3:, 3:]))))
