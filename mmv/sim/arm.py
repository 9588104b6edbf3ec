"""The fixed geometry of the simulator's 6-DOF arm sessions: an eye-in-hand camera on a flange
(or eye-to-hand, above the table), the board fixed; the stations are drawn by
:mod:`mmv.sim.arm_protocol`.

The board lies on the robot's table; each station puts the camera ``distance_mm`` from a point
of the board (near its centre), looking along a direction up to ``arm_tilt_deg`` from the
board's normal in any azimuth, rolled about its optical axis anywhere in ``arm_roll_range_deg``
(the whole circle by default, as real arm datasets are), with the whole plate in view. The
flange pose follows from the camera's:

    T_base_end = T_base_board @ inv(T_cam_board) @ inv(X)

and the robot reports it with Gaussian noise (``arm_translation_noise_mm`` per base axis,
``arm_rotation_noise_deg`` per axis of a rotation vector in the end frame). A share
``arm_correlated_noise`` of each variance is not drawn anew per station but is a smooth
function of where the flange is, as a robot's kinematic errors are
(:class:`~mmv.sim.arm_protocol.PoseCorrelatedError`). The dataset gets ``end_pose`` stations
(docs/formats.md), three a group. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec, rot_x

Array = NDArray[np.float64]

# The default true X of an arm session: a camera beside the flange, 30 mm out along its axis,
# turned by about a degree (the size of a typical eye-in-hand mount, e.g. ViSP's tutorial rig).
ARM_HAND_EYE_ROTVEC_DEG = (-0.15, 0.38, 1.18)
ARM_HAND_EYE_T_MM = (-36.0, -59.0, 30.0)
# Eye-to-hand: the camera 900 mm above the table, looking down, turned a little; the board
# 80 mm out from the flange.
E2H_CAMERA_ROTVEC_DEG = (1.5, -2.0, 20.0)
E2H_CAMERA_T_MM = (450.0, 30.0, 900.0)
E2H_BOARD_OFFSET_MM = 80.0
# Where the board's centre lies on the table, in base, mm; the board faces up (+z of base).
ARM_BOARD_CENTRE_BASE_MM = (500.0, 0.0, 0.0)
# Each view aims at a point within this fraction of the pattern's size from its centre.
AIM_SPREAD = 0.15
# The screening interval delta is this many times the robot's rotation noise: the angle of a
# motion between two noisy poses is off by sqrt(2) sigma (1 sigma per pose along its axis),
# the camera's by about as much again, so theta_A +- 2 delta = +- 6 sigma keeps a good group
# with near certainty and still refuses a station with a wrong corner order (degrees off).
PRECISION_PER_NOISE = 3.0
# Precision fields when the robot is exact: the dataset needs positive values.
EXACT_PRECISION = 1e-3


def arm_hand_eye(eye_to_hand: bool = False) -> Array:
    """(4, 4) the default X of arm sessions: ``T_end_cam`` (``ARM_HAND_EYE_*``), or for
    eye-to-hand ``T_base_cam``, a camera above the table looking down at the workspace."""
    if eye_to_hand:
        return homogeneous(rot_x(np.pi) @ matrix_from_rotvec(np.radians(E2H_CAMERA_ROTVEC_DEG)),
                           np.array(E2H_CAMERA_T_MM))
    return homogeneous(matrix_from_rotvec(np.radians(ARM_HAND_EYE_ROTVEC_DEG)),
                       np.array(ARM_HAND_EYE_T_MM))


def arm_T_base_board(centre_board_mm: Array, eye_to_hand: bool = False) -> Array:
    """(4, 4) where the board rests: ``T_base_board``, the board face up on the table, its
    centre at ``ARM_BOARD_CENTRE_BASE_MM``, its x along base x (its normal z along base -z);
    for eye-to-hand ``T_end_board``, the board on the flange, its centre
    ``E2H_BOARD_OFFSET_MM`` out along the flange's z, its printed face looking that way.

    Parameters
    ----------
    centre_board_mm : (3,) the pattern's centre in the board frame, mm.
    """
    R = rot_x(np.pi)
    centre = np.array([0.0, 0.0, E2H_BOARD_OFFSET_MM]) if eye_to_hand else \
        np.array(ARM_BOARD_CENTRE_BASE_MM)
    return homogeneous(R, centre - R @ centre_board_mm)


def camera_in_board(tilt_rad: float, azimuth_rad: float, roll_rad: float, aim_board_mm: Array,
                    distance_mm: float) -> Array:
    """(4, 4) ``T_board_cam`` of a camera ``distance_mm`` from ``aim_board_mm``, looking at it.

    The optical axis (cam z) is the viewing direction ``(sin t cos a, sin t sin a, cos t)`` in
    the board frame (towards the board's printed face, which looks along -z); at roll 0 the
    camera's x is the board's x projected onto the image plane, so tilt = roll = 0 is the
    pan/tilt home view. Degenerate only at tilt 90 deg.
    """
    z = np.array([np.sin(tilt_rad) * np.cos(azimuth_rad),
                  np.sin(tilt_rad) * np.sin(azimuth_rad), np.cos(tilt_rad)])
    x0 = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z, x0)
    x = np.cos(roll_rad) * x0 + np.sin(roll_rad) * y0
    R_board_cam = np.column_stack([x, np.cross(z, x), z])
    return homogeneous(R_board_cam, np.asarray(aim_board_mm, float) - distance_mm * z)


def perturbed_pose(T: Array, translation_mm: float, rotation_deg: float,
                   rng: np.random.Generator) -> Array:
    """(4, 4) ``T`` as a robot reports it: ``R @ Exp(w)``, ``t + e``, w and e Gaussian with
    std ``rotation_deg`` (per axis of the end frame) and ``translation_mm`` (per base axis).
    Always draws six numbers, so noise-free and noisy sessions share their views."""
    w = np.radians(rotation_deg) * rng.standard_normal(3)
    e = translation_mm * rng.standard_normal(3)
    return homogeneous(T[:3, :3] @ matrix_from_rotvec(w), T[:3, 3] + e)
