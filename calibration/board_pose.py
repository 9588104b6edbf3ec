"""The board pose seen by the camera, from its detected corners (PnP).

Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.geometry import homogeneous

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BoardPose:
    """``T_cam_board`` (4, 4) and the RMS reprojection error of the corners, pixels."""

    T_cam_board: Array
    rms_px: float


def board_pose_from_corners(q_px: Array, p_board_mm: Array, camera: CameraModel) -> BoardPose:
    """Solve PnP for a planar board: IPPE for the start, then Levenberg-Marquardt.

    Parameters
    ----------
    q_px : (N, 2) detected corners, pixels.
    p_board_mm : (N, 3) the same corners in the board frame, mm (z = 0).
    camera : intrinsics with distortion.
    """
    q = np.ascontiguousarray(np.asarray(q_px, dtype=float).reshape(-1, 1, 2))
    p = np.ascontiguousarray(np.asarray(p_board_mm, dtype=float).reshape(-1, 1, 3))
    ok, rvec, tvec = cv2.solvePnP(p, q, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(p, q, camera.K, camera.dist)
    rvec, tvec = cv2.solvePnPRefineLM(
        p, q, camera.K, camera.dist, rvec, tvec,
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-14),
    )
    R, _ = cv2.Rodrigues(rvec)
    T = homogeneous(R, tvec.ravel())
    residual = project_from(T, p.reshape(-1, 3), camera) - q.reshape(-1, 2)
    return BoardPose(T, float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))))
