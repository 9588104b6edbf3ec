"""Rigid transforms, rotations and the bionic-eye kinematics.

Conventions: ``docs/conventions.md`` (``T_a_b`` maps frame b into frame a; mm; radians inside).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def rot_x(angle_rad: float) -> Array:
    """(3, 3) rotation about x by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> Array:
    """(3, 3) rotation about y by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> Array:
    """(3, 3) rotation about z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform(R: Array, t_mm: Array | None = None) -> Array:
    """(4, 4) homogeneous transform from a (3, 3) rotation and a (3,) translation in mm."""
    T = np.eye(4)
    T[:3, :3] = R
    if t_mm is not None:
        T[:3, 3] = np.asarray(t_mm, dtype=float).reshape(3)
    return T


def invert(T: Array) -> Array:
    """Inverse of a (4, 4) rigid transform: ``T_b_a`` from ``T_a_b``."""
    R = T[:3, :3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def apply(T: Array, p: Array) -> Array:
    """Map (N, 3) points of frame b into frame a with ``T_a_b``."""
    p = np.asarray(p, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def t_base_end(pitch_rad: float, yaw_rad: float) -> Array:
    """(4, 4) ``T_base_end`` of one eye module: ``Rot_y(yaw) @ Rot_x(pitch)`` (paper eq. 4)."""
    return transform(rot_y(yaw_rad) @ rot_x(pitch_rad))


def project_to_so3(M: Array) -> Array:
    """Nearest rotation (Frobenius norm) to a (3, 3) matrix, via SVD with det +1."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def axis_angle_from_matrix(R: Array) -> tuple[Array, float]:
    """Unit axis (3,) and angle in [0, pi] of a (3, 3) rotation.

    Uses scipy's rotation vector, which stays accurate near 0 and near pi.
    """
    # scipy.spatial takes a third of a second to import: only where a rotation needs it.
    from scipy.spatial.transform import Rotation

    rotvec = Rotation.from_matrix(R).as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return rotvec / angle, angle


def rotation_angle(R: Array) -> float:
    """Angle in [0, pi] of a (3, 3) rotation (the screening's invariant)."""
    return axis_angle_from_matrix(R)[1]


def matrix_from_rotvec(rotvec: Array) -> Array:
    """(3, 3) rotation from a rotation vector (axis times angle, radians)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(rotvec, dtype=float)).as_matrix()


def rotation_error_rad(R_a: Array, R_b: Array) -> float:
    """Angle of ``R_a^T R_b``: how far apart two rotations are."""
    return rotation_angle(R_a.T @ R_b)
