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
    x = _gauss_newton_polish(p, q, camera, np.r_[rvec.ravel(), tvec.ravel()])
    R, _ = cv2.Rodrigues(x[:3])
    T = homogeneous(R, x[3:])
    residual = project_from(T, p.reshape(-1, 3), camera) - q.reshape(-1, 2)
    return BoardPose(T, float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))))


def _gauss_newton_polish(p: Array, q: Array, camera: CameraModel, x: Array,
                         max_steps: int = 4) -> Array:
    """(6,) rvec and tvec at the reprojection minimum, from a start near it.

    OpenCV's Levenberg-Marquardt can stop while its damping is still large: from an IPPE
    start already at 4e-7 px it takes steps so short that its step criterion ends it at
    3.9e-7 px (8e-6 mm off on a noise-free view), and which view it does that on moves with
    the last bit of the corners (a BLAS kernel, a numpy release). Undamped Gauss-Newton from
    there is in its quadratic basin: each step is taken only while it lowers the cost, so on
    a view that is converged already it changes nothing.
    """
    def residual(x: Array) -> tuple[Array, Array]:
        proj, J = cv2.projectPoints(p, x[:3], x[3:], camera.K, camera.dist)
        return (proj - q).ravel(), J[:, :6]

    r, J = residual(x)
    cost = float(r @ r)
    for _ in range(max_steps):
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        r_new, J_new = residual(x + step)
        cost_new = float(r_new @ r_new)
        if not cost_new < cost:
            break
        x, r, J, cost = x + step, r_new, J_new, cost_new
    return x


def board_pose_in_other_order(pose: BoardPose, p_board_mm: Array,
                              p_other_mm: Array) -> BoardPose:
    """The pose PnP gives for the same pixels under another of a symmetric board's orders.

    When ``p_other_mm`` is ``p_board_mm`` moved by a symmetry S of the board (a half or
    quarter turn in its plane, ``p_other = S p_board``), PnP's cost under the other order at
    ``T`` is its cost under the first at ``T S``, so its solution is ``T_cam_board S^-1``
    with the same residual: one PnP per view instead of one per order.

    Parameters
    ----------
    pose : the board pose solved from ``p_board_mm``.
    p_board_mm, p_other_mm : (N, 3) mm, board; the same board points in two orders.

    Raises
    ------
    ValueError
        If the two are not one turn in the board's plane apart (not a symmetry of it).
    """
    p, o = np.asarray(p_board_mm, float), np.asarray(p_other_mm, float)
    # The board is the plane z = 0, so S turns about z: its angle from the centred points
    # (a closed form, not an SVD: this runs per view and order).
    a, b = p[:, :2] - p[:, :2].mean(axis=0), o[:, :2] - o[:, :2].mean(axis=0)
    angle = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    turned = np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]])
    t = o.mean(axis=0) - turned.mean(axis=0)
    if np.abs(turned + t - o).max() > 1e-9 * max(float(np.abs(p).max()), 1.0):
        raise ValueError("the two orders are not a symmetry of the board")
    return BoardPose(pose.T_cam_board @ homogeneous(R.T, -R.T @ t), pose.rms_px)
