"""Shared synthetic data for the calibration tests."""

import numpy as np

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.geometry import homogeneous, invert, matrix_from_rotvec
from mmv.calibration.stations import CornerStation

ARM_CAMERA = CameraModel((640, 480),
                         np.array([[560.0, 0, 319.5], [0, 560.0, 239.5], [0, 0, 1]]),
                         np.array([-0.1, 0.05, 0, 0, 0]))
ARM_BOARD = Board((9, 6), 25.0)
ARM_X = homogeneous(matrix_from_rotvec([0.01, -0.02, 0.3]), np.array([-36.0, -58.0, 30.0]))


def arm_stations(n: int, seed: int, bad: int | tuple[int, ...] | None = None,
                 bad_mm: float = 2.0, robot_noise: tuple[float, float] = (0.0, 0.0),
                 corner_noise_px: float = 0.0,
                 field: tuple[float, float] = (0.0, 0.0)) -> list[CornerStation]:
    """Eye-in-hand arm stations over the roll circle, one group, exact unless asked: the
    robot reading of the ``bad`` stations is ``bad_mm`` off along the end's x; every reading
    carries ``robot_noise`` = (deg per axis, mm per axis) and every corner
    ``corner_noise_px``. ``field`` = (deg, mm) adds a pose-correlated error, linear in the
    flange's offset from the stations' mean position over 100 mm, with entries of that std
    (a rotation in the end frame, a translation in base)."""
    rng = np.random.default_rng(seed)
    noise_rng = np.random.default_rng([seed, 1])
    field_rng = np.random.default_rng([seed, 2])
    B_field = np.radians(field[0]) * field_rng.standard_normal((3, 3))
    A_field = field[1] * field_rng.standard_normal((3, 3))
    bad = () if bad is None else (bad,) if isinstance(bad, int) else bad
    p = ARM_BOARD.corners_mm()
    centre = p.mean(axis=0)
    T_base_board = homogeneous(np.eye(3), np.array([400.0, 0.0, 0.0]))
    views = []
    for _ in range(n):
        tilt = matrix_from_rotvec(np.radians(np.r_[rng.uniform(-25, 25, 2), 0.0]))
        R = tilt @ matrix_from_rotvec([0.0, 0.0, rng.uniform(0, 2 * np.pi)])
        T_cb = homogeneous(R, np.array([0.0, 0.0, 450.0]) - R @ centre)
        views.append((T_cb, T_base_board @ invert(T_cb) @ invert(ARM_X)))
    middle = np.mean([T_be[:3, 3] for _, T_be in views], axis=0)
    out = []
    for i, (T_cb, T_be) in enumerate(views):
        u = (T_be[:3, 3] - middle) / 100.0
        T_be = homogeneous(T_be[:3, :3] @ matrix_from_rotvec(B_field @ u),
                           T_be[:3, 3] + A_field @ u)
        q = project_from(T_cb, p, ARM_CAMERA) + \
            corner_noise_px * noise_rng.standard_normal((len(p), 2))
        if i in bad:
            T_be = T_be @ homogeneous(np.eye(3), np.array([bad_mm, 0.0, 0.0]))
        rot_deg, trans_mm = robot_noise
        T_be = homogeneous(matrix_from_rotvec(np.radians(rot_deg) * noise_rng.standard_normal(3))
                           @ T_be[:3, :3], T_be[:3, 3] + trans_mm * noise_rng.standard_normal(3))
        out.append(CornerStation(0, i, q, p, None, T_be, T_cb))
    return out
