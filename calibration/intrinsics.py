"""Camera intrinsics and distortion from checkerboard views (``cv2.calibrateCamera``)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.errors import GeometryError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IntrinsicsResult:
    """Calibrated camera, overall RMS and per-view RMS reprojection error (pixels)."""

    camera: CameraModel
    rms_px: float
    per_view_rms_px: tuple[float, ...]


def calibrate_intrinsics(
    views_q_px: list[Array], p_board_mm: Array | list[Array], image_size: tuple[int, int]
) -> IntrinsicsResult:
    """Calibrate K and the 5-term distortion from several views of one board.

    Parameters
    ----------
    views_q_px : per view (N_v, 2) corners, pixels.
    p_board_mm : (N, 3) corners in the board frame, mm, the same for every view; or per view
        (N_v, 3) the board points of that view's corners (a partly seen ChArUco board).
    image_size : (width, height), pixels.
    """
    if len(views_q_px) < 3:
        raise GeometryError(
            f"intrinsics need at least 3 views with the board found, got {len(views_q_px)}; "
            "add intrinsics images with the board tilted in different directions"
        )
    per_view = p_board_mm if isinstance(p_board_mm, list) else [p_board_mm] * len(views_q_px)
    obj = [np.ascontiguousarray(p, dtype=np.float32).reshape(-1, 1, 3) for p in per_view]
    img = [np.ascontiguousarray(q, dtype=np.float32).reshape(-1, 1, 2) for q in views_q_px]
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-12)
    rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(
        obj, img, tuple(int(v) for v in image_size), None, None, criteria=criteria
    )
    camera = CameraModel(tuple(image_size), K, dist.ravel()[:5])
    return IntrinsicsResult(camera, float(rms), tuple(float(v) for v in per_view.ravel()))
