"""Corner stations of a camera on any chain of revolute joints, for the chain fit's tests and
benchmark (:func:`mmv.calibration.kinematics.fit_chain`).

The pan/tilt simulator (:mod:`mmv.sim.pantilt`) renders its own head; a chain of another
shape (yaw-pitch-roll, a positioner, or a turntable, whose one axis leaves X undetermined)
has no capture protocol in mmv, so its
stations are made here directly: a board of 7 x 6 corners at 30 mm, 640 mm before the camera
at zero readings, seen by a 1280 x 960 camera at f = 1100 px through the true chain at the
given readings, and each corner moved by Gaussian noise; each station's board pose is PnP's of
those corners. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.board_pose import board_pose_from_corners
from mmv.calibration.camera import CameraModel, project
from mmv.calibration.geometry import homogeneous, invert, matrix_from_rotvec
from mmv.calibration.kinematics import Chain, PoseStation
from mmv.calibration.stations import CornerStation

Array = NDArray[np.float64]

CAMERA = CameraModel((1280, 960), np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 480.0],
                                            [0.0, 0.0, 1.0]]), np.zeros(5))
X_TRUE = homogeneous(matrix_from_rotvec(np.radians([2.0, -3.0, 1.5])),
                     np.array([40.0, -25.0, 30.0]))
BOARD_TRUE = homogeneous(matrix_from_rotvec(np.radians([1.0, 2.0, 0.5])),
                         np.array([30.0, -20.0, 640.0]))
GRID_MM = np.array([[x, y, 0.0] for y in range(6) for x in range(7)]) * 30.0 - [90.0, 75.0, 0.0]


@dataclass(frozen=True)
class ChainSession:
    """Stations of a camera on ``chain`` and what made them. The stations' ``end_pose`` is the
    nominal chain's (what a dataset's own chain gives the pose-based methods)."""

    stations: tuple[CornerStation, ...]
    readings_deg: Array  # (S, n) joint order
    approach: Array | None  # (S, n) signs
    camera: CameraModel
    X: Array
    T_base_board: Array


def chain_session(true_chain: Chain, nominal: Chain, readings_deg: ArrayLike,
                  approach: ArrayLike | None, noise_px: float, seed: int,
                  camera: CameraModel = CAMERA, X: Array = X_TRUE,
                  T_base_board: Array = BOARD_TRUE, count_deg: float = 0.0) -> ChainSession:
    """Corner stations at ``readings_deg`` (S, n) reached from ``approach`` (S, n signs, or
    None: the middle of any backlash) through ``true_chain``; corners with ``noise_px``.
    With ``count_deg``, an encoder's count, each joint truly stands anywhere within half a
    count of its reading (uniform: the quantisation the fit's reading prior describes)."""
    rng = np.random.default_rng(seed)
    readings = np.asarray(readings_deg, float)
    sides = None if approach is None else np.asarray(approach, int)
    stations = []
    for k, r in enumerate(readings):
        side: Sequence[int] | None = None if sides is None else sides[k]
        true_r = r + rng.uniform(-count_deg / 2, count_deg / 2, r.shape) if count_deg else r
        T = invert(true_chain.T_base_end(true_r, side) @ X) @ T_base_board
        q = project(GRID_MM @ T[:3, :3].T + T[:3, 3], camera)
        q = q + rng.normal(0.0, noise_px, q.shape)
        stations.append(CornerStation(0, k, q, GRID_MM, None, nominal.T_base_end(r, side),
                                      board_pose_from_corners(q, GRID_MM, camera).T_cam_board))
    return ChainSession(tuple(stations), readings, sides, camera, X, T_base_board)


def pose_stations(session: ChainSession) -> tuple[PoseStation, ...]:
    """The session's stations as board poses alone: PnP of each station's noisy corners (what
    a board-pose dataset gives; the noise correlated as PnP's is)."""
    return tuple(PoseStation(s.group, s.station, s.T_cam_board) for s in session.stations)
