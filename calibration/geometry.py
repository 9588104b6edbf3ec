"""Rigid transforms, rotations and the bionic-eye kinematics.

Conventions: ``docs/conventions.md`` (``T_a_b`` maps frame b into frame a; mm; radians inside).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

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


def homogeneous(R: Array, t_mm: Array | None = None) -> Array:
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


def transform_points(T: Array, p: Array) -> Array:
    """Map (N, 3) points of frame b into frame a with ``T_a_b``."""
    p = np.asarray(p, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def T_base_end_from_angles(pitch_rad: float, yaw_rad: float) -> Array:
    """(4, 4) ``T_base_end`` of one eye module: ``Rot_y(yaw) @ Rot_x(pitch)`` (paper eq. 4)."""
    return homogeneous(rotations_from_angles(pitch_rad, yaw_rad))


def rotations_from_angles(pitch_rad: ArrayLike, yaw_rad: ArrayLike) -> Array:
    """(..., 3, 3) ``R_base_end = Rot_y(yaw) @ Rot_x(pitch)`` (paper eq. 4) of (...) angles.

    The product written out: each entry is one product of a cosine or sine, as the matrix
    product gives it, for a whole stack of stations at once.
    """
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    R = np.zeros(np.broadcast(cp, cy).shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cy, sy * sp, sy * cp
    R[..., 1, 1], R[..., 1, 2] = cp, -sp
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sy, cy * sp, cy * cp
    return R


def project_to_so3(M: Array) -> Array:
    """Nearest rotation (Frobenius norm) to a (3, 3) matrix, via SVD with det +1."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rotvec_from_matrix(R: Array) -> Array:
    """(..., 3) rotation vectors (axis times angle in [0, pi], rad) of (..., 3, 3) rotations.

    The unit quaternion from the largest of the trace and the diagonal entries (Markley's
    choice, as scipy's ``Rotation.from_matrix``), then ``2 atan2(|v|, w)`` along its vector
    part ``v``: accurate near 0 and near pi. numpy only, as :func:`matrix_from_rotvec`.
    """
    R = np.asarray(R, dtype=float)
    M = R.reshape(-1, 3, 3)
    diagonal = np.einsum("nii->ni", M)
    trace = diagonal.sum(axis=1)
    choice = np.argmax(np.column_stack([diagonal, trace]), axis=1)
    q = np.empty((len(M), 4))  # x, y, z, w
    # Only the choices some rotation takes: most calls convert one rotation.
    rows = np.flatnonzero(choice == 3)
    if rows.size:
        q[rows] = np.column_stack([M[rows, 2, 1] - M[rows, 1, 2], M[rows, 0, 2] - M[rows, 2, 0],
                                   M[rows, 1, 0] - M[rows, 0, 1], 1 + trace[rows]])
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        rows = np.flatnonzero(choice == i)
        if not rows.size:
            continue
        q[rows, i] = 1 - trace[rows] + 2 * M[rows, i, i]
        q[rows, j] = M[rows, j, i] + M[rows, i, j]
        q[rows, k] = M[rows, k, i] + M[rows, i, k]
        q[rows, 3] = M[rows, k, j] - M[rows, j, k]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    sin_half = np.linalg.norm(q[:, :3], axis=1)
    angle = 2 * np.arctan2(sin_half, q[:, 3])
    # angle / sin(angle / 2), by its series where both vanish.
    small = angle < 1e-3
    scale = np.where(small, 2 + angle**2 / 12 + 7 * angle**4 / 2880,
                     angle / np.where(small, 1.0, sin_half))
    return (scale[:, None] * q[:, :3]).reshape(R.shape[:-2] + (3,))


def axis_angle_from_matrix(R: Array) -> tuple[Array, float]:
    """Unit axis (3,) and angle in [0, pi] of a (3, 3) rotation (:func:`rotvec_of`, accurate
    near 0 and near pi)."""
    rotvec = rotvec_of(R)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return rotvec / angle, angle


def rotation_angles(R: Array) -> Array:
    """(...) angles in [0, pi] of (..., 3, 3) rotations, a whole stack at once.

    ``atan2(|vee(R - R^T)| / 2, (trace - 1) / 2)``: the sine and cosine of the angle, each
    to round-off, so the angle is too at any angle (near pi the axis is what ``R - R^T``
    loses, and the angle does not need it). A fifth of the time of the quaternion
    (:func:`rotvec_from_matrix`), and the screening takes a stack per group per solve.
    """
    R = np.asarray(R, dtype=float)
    sine = 0.5 * np.sqrt((R[..., 2, 1] - R[..., 1, 2]) ** 2 + (R[..., 0, 2] - R[..., 2, 0]) ** 2
                         + (R[..., 1, 0] - R[..., 0, 1]) ** 2)
    cosine = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return np.arctan2(sine, cosine)


def rotation_angle(R: Array) -> float:
    """Angle in [0, pi] of a (3, 3) rotation (the screening's invariant)."""
    return float(rotation_angles(R))


def matrix_from_rotvec(rotvec: Array) -> Array:
    """(..., 3, 3) rotations from (..., 3) rotation vectors (axis times angle, radians).

    Through the unit quaternion, with the series of ``sin(angle / 2) / angle`` below 1e-3:
    the arithmetic of scipy's ``Rotation.from_rotvec(...).as_matrix()``, in numpy only
    (scipy.spatial takes a third of a second to import).
    """
    v = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(v, axis=-1)
    small = angle <= 1e-3
    a2 = angle * angle
    scale = np.where(small, 0.5 - a2 / 48 + a2 * a2 / 3840,
                     np.sin(angle / 2) / np.where(small, 1.0, angle))
    q = scale[..., None] * v
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    w = np.cos(angle / 2)
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    # Entry by entry into one array: the refinement converts a few rotations at a time,
    # where nested np.stack calls cost more than the arithmetic.
    R = np.empty(v.shape[:-1] + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = 2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = 2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2
    return R


def rotation_error_rad(R_a: Array, R_b: Array) -> float:
    """Angle of ``R_a^T R_b``: how far apart two rotations are."""
    return rotation_angle(R_a.T @ R_b)


def quaternion_xyzw(R: Array) -> Array:
    """(4,) unit quaternion (x, y, z, w) of a (3, 3) rotation: Hamilton, scalar last (ROS's
    order), with the sign that makes w >= 0.

    Shepperd's method: from the largest of ``1 + trace`` and ``1 + 2 R_ii - trace``, so that
    no square root is taken of a small number (numpy alone, as :func:`matrix_from_rotvec`).
    """
    R = np.asarray(R, float)
    t = np.trace(R)
    k = int(np.argmax([R[0, 0], R[1, 1], R[2, 2], t]))
    if k == 3:
        w = np.sqrt(1.0 + t) / 2
        q = np.array([(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                      (R[1, 0] - R[0, 1]) / (4 * w), w])
    else:
        i, j, m = k, (k + 1) % 3, (k + 2) % 3
        q = np.zeros(4)
        q[i] = np.sqrt(max(1.0 + 2 * R[i, i] - t, 0.0)) / 2
        q[j] = (R[j, i] + R[i, j]) / (4 * q[i])
        q[m] = (R[m, i] + R[i, m]) / (4 * q[i])
        q[3] = (R[m, j] - R[j, m]) / (4 * q[i])
    q = q / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quaternion_xyzw(q_xyzw: Array) -> Array:
    """(3, 3) rotation of a quaternion (x, y, z, w), Hamilton, scalar last, normalised first
    (scipy's ``Rotation.from_quat(q).as_matrix()``, in numpy only: every calibration file
    read checks its q_xyzw, and scipy.spatial takes a third of a second to import)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rpy_from_matrix(R: Array) -> Array:
    """(3,) URDF's roll, pitch, yaw in radians: fixed axes, ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Pitch in [-90, 90] deg; at +-90 deg (roll and yaw turn about one axis) yaw is 0 and roll
    takes the whole turn, as scipy's ``as_euler("xyz")`` gives (numpy alone: scipy.spatial
    takes a third of a second to import).
    """
    R = np.asarray(R, float)
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    if np.hypot(R[2, 1], R[2, 2]) < 1e-9:
        # R = Rz(yaw) Ry(+-90) Rx(roll) depends on roll -+ yaw only.
        return np.array([float(np.arctan2(np.sign(pitch) * R[0, 1], R[1, 1])), pitch, 0.0])
    return np.array([float(np.arctan2(R[2, 1], R[2, 2])), pitch,
                     float(np.arctan2(R[1, 0], R[0, 0]))])


def cross(a: Array, b: Array) -> Array:
    """``a x b`` over the last axis of (..., 3) arrays (broadcast), as ``np.cross`` computes
    it: written out, because np.cross's checks and axis moves cost more than its arithmetic on
    the refinement's stacks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def matmul3(A: Array, B: Array) -> Array:
    """``A @ B`` of stacks (..., m, 3) and (..., 3, n), broadcast, written out over the inner
    size 3: numpy's matmul takes a stack one tiny product at a time."""
    return (A[..., :, 0, None] * B[..., None, 0, :] + A[..., :, 1, None] * B[..., None, 1, :]
            + A[..., :, 2, None] * B[..., None, 2, :])


def skew(v: Array) -> Array:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors: ``skew(a) @ b = a x b``."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def left_jacobian(phi: Array) -> Array:
    """(..., 3, 3) left Jacobians of SO(3) of (..., 3) rotation vectors:
    ``Exp(phi + d) ~= Exp(J_l(phi) d) @ Exp(phi)``."""
    phi = np.asarray(phi, float)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    P = skew(phi)
    # Below 1e-8 rad the first-order term alone: the others vanish to rounding.
    small = theta < 1e-8
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5, (1 - np.cos(t)) / t**2)
    b = np.where(small, 0.0, (t - np.sin(t)) / t**3)
    return np.eye(3) + a * P + b * P @ P


def rotvec_of(R: Array) -> Array:
    """(3,) rotation vector (rad) of a (3, 3) rotation: this runs per station per solve.

    Below 120 degrees (trace > 0), ``s = vee(R - R^T) / 2`` is ``sin(angle)`` along the axis
    and ``angle = atan2(|s|, (trace - 1) / 2)``, accurate to round-off at any small angle
    (OpenCV's Rodrigues rounds rotations under about 5e-6 rad to zero and loses digits below
    1e-3, 4e-10 relative there, and a refinement re-referenced at its solution must keep a
    correction that small). One matrix at a time, a tenth of the time of
    :func:`rotvec_from_matrix`, which is for stacks and serves beyond 120 degrees, where
    ``R - R^T`` loses the axis.
    """
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0:
        s = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        sin_angle = float(np.sqrt(s @ s))
        if sin_angle == 0.0:
            return np.zeros(3)
        return s * (np.arctan2(sin_angle, 0.5 * (trace - 1.0)) / sin_angle)
    return rotvec_from_matrix(R)


def pitch_yaw_of(R_base_end: Array) -> Array:
    """(2,) pitch and yaw (rad) of ``R = Rot_y(yaw) @ Rot_x(pitch)`` (paper eq. 4)."""
    return np.array([np.arctan2(-R_base_end[1, 2], R_base_end[1, 1]),
                     np.arctan2(-R_base_end[2, 0], R_base_end[0, 0])])


def T_base_end_from_joints(axes: ArrayLike, points_mm: ArrayLike, q_rad: ArrayLike) -> Array:
    """(4, 4) ``T_base_end`` of a chain of revolute joints by the product of exponentials:
    ``exp(S_1 q_1) ... exp(S_n q_n)``, joints from the base outwards (docs/formats.md,
    "Platform kinematics").

    Parameters
    ----------
    axes : (n, 3) each joint's axis direction in the base frame at zero readings (normalised
        here).
    points_mm : (n, 3) a point on each axis, base frame at zero readings, mm.
    q_rad : (n,) joint angles, rad.

    The end frame is the base frame at zero angles. The ideal pan/tilt head, yaw about
    ``e_y`` then pitch about ``e_x`` through the origin, gives :func:`T_base_end_from_angles`.
    """
    T = np.eye(4)
    for axis, point, q in zip(np.asarray(axes, float), np.asarray(points_mm, float),
                              np.asarray(q_rad, float)):
        R = matrix_from_rotvec(axis / np.linalg.norm(axis) * q)
        T = T @ homogeneous(R, point - R @ point)
    return T


def mean_pose(poses: Sequence[Array]) -> Array:
    """(4, 4) a robust middle of rigid poses: the chordal mean of the rotations (the
    rotation nearest their sum) and the median of the translations."""
    U, _, Vt = np.linalg.svd(sum(np.asarray(T, float)[:3, :3] for T in poses))
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return homogeneous(U @ D @ Vt, np.median([np.asarray(T, float)[:3, 3] for T in poses],
                                             axis=0))
