"""The pinhole camera with OpenCV's lens distortion: projection and exact undistortion.

Conventions: ``docs/conventions.md`` (cam frame x right, y down, z forward; pixel centres).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.errors import InputError

Array = NDArray[np.float64]

# OpenCV's distortion models: (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]).
DIST_LENGTHS = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera.

    Attributes
    ----------
    image_size : (width, height) in pixels.
    K : (3, 3) camera matrix, pixels.
    dist : (k,) OpenCV distortion coefficients, k in 4, 5, 8, 12, 14.
    """

    image_size: tuple[int, int]
    K: Array
    dist: Array

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if K.shape != (3, 3):
            raise InputError(f"camera K must be 3x3, got shape {K.shape}")
        if dist.size not in DIST_LENGTHS:
            raise InputError(
                f"camera dist must have 4, 5, 8, 12 or 14 coefficients, got {dist.size}"
            )
        w, h = (int(v) for v in self.image_size)
        if w <= 0 or h <= 0:
            raise InputError(f"camera image_size must be positive, got {self.image_size}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", (w, h))


def project(p_cam_mm: Array, camera: CameraModel) -> Array:
    """Project (N, 3) points in the cam frame (mm) to (N, 2) pixels, with distortion."""
    p = np.ascontiguousarray(np.asarray(p_cam_mm, dtype=float).reshape(-1, 3))
    q, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    return q.reshape(-1, 2)


def project_from(T_cam_x: Array, p_x_mm: Array, camera: CameraModel) -> Array:
    """Project (N, 3) points of frame x into the camera posed by ``T_cam_x``: (N, 2) pixels."""
    R = np.ascontiguousarray(T_cam_x[:3, :3])
    rvec, _ = cv2.Rodrigues(R)
    p = np.ascontiguousarray(np.asarray(p_x_mm, dtype=float).reshape(-1, 3))
    q, _ = cv2.projectPoints(p, rvec, T_cam_x[:3, 3].copy(), camera.K, camera.dist)
    return q.reshape(-1, 2)


def project_with_jacobian(p_cam_mm: Array, camera: CameraModel) -> tuple[Array, Array]:
    """Pixels (P, 2) of (P, 3) cam-frame points and ``d q / d p_cam`` (P, 2, 3), px/mm.

    Projecting with a zero pose makes OpenCV's Jacobian with respect to tvec exactly the
    derivative with respect to the point, distortion included.
    """
    p = np.ascontiguousarray(p_cam_mm.reshape(-1, 3))
    q, jac = cv2.projectPoints(p, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    return q.reshape(-1, 2), jac[:, 3:6].reshape(-1, 2, 3)




def _distort_normalized(x: Array, y: Array, dist: Array) -> tuple[Array, ...]:
    """Apply the 5-term Brown-Conrady model to normalised points (N,) x, (N,) y.

    Returns the distorted ``xd, yd`` and the Jacobian's entries ``d(xd, yd) / d(x, y)``,
    each (N,), row by row.
    """
    k1, k2, p1, p2, k3 = dist[:5]
    xx, yy, xy = x * x, y * y, x * y
    r2 = xx + yy
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
    xd = x * radial + 2 * p1 * xy + p2 * (r2 + 2 * xx)
    yd = y * radial + p1 * (r2 + 2 * yy) + 2 * p2 * xy
    j01 = 2 * dradial * xy + 2 * p1 * x + 2 * p2 * y
    j00 = radial + 2 * dradial * xx + 2 * p1 * y + 6 * p2 * x
    j11 = radial + 2 * dradial * yy + 6 * p1 * y + 2 * p2 * x
    return xd, yd, j00, j01, j01, j11


def undistort_exact(q_px: Array, camera: CameraModel, iterations: int = 20) -> Array:
    """Normalised undistorted coordinates (N, 2) of pixels (N, 2), by Newton's method.

    Unlike ``cv2.undistortPoints`` (a fixed five-step iteration) this converges to the
    forward model's precision across the whole image, which the simulator's renderer needs so
    that its images agree with ``project`` to far below a pixel. Only the 4/5-term model.
    """
    dist = np.zeros(5)
    dist[: min(5, camera.dist.size)] = camera.dist[:5]
    if camera.dist.size > 5 and np.any(camera.dist[5:] != 0):
        raise InputError("exact undistortion supports the 5-coefficient model only")
    K = camera.K
    q = np.asarray(q_px, dtype=float).reshape(-1, 2)
    target = np.stack(
        [(q[:, 0] - K[0, 2] - K[0, 1] * (q[:, 1] - K[1, 2]) / K[1, 1]) / K[0, 0],
         (q[:, 1] - K[1, 2]) / K[1, 1]],
        axis=1,
    )
    # cv2's fixed iteration is a good start; Newton with the explicit 2x2 inverse polishes it,
    # each point until its step is below 1e-14 (its error then far below: quadratic).
    xy = cv2.undistortPoints(q.reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    active = np.arange(len(xy))
    for _ in range(iterations):
        x, y = xy[active, 0], xy[active, 1]
        xd, yd, j00, j01, j10, j11 = _distort_normalized(x, y, dist)
        rx, ry = xd - target[active, 0], yd - target[active, 1]
        det = j00 * j11 - j01 * j10
        dx = (j11 * rx - j01 * ry) / det
        dy = (j00 * ry - j10 * rx) / det
        xy[active, 0] = x - dx
        xy[active, 1] = y - dy
        active = active[np.maximum(np.abs(dx), np.abs(dy)) >= 1e-14]
        if not active.size:
            break
    return xy
