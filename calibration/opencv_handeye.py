"""The one adapter around OpenCV's hand-eye solvers: ``cv2.calibrateHandEye`` (Tsai, Park,
Horaud, Andreff, Daniilidis) and ``cv2.calibrateRobotWorldHandEye`` (Shah, Li).

OpenCV's names map to ours (docs/conventions.md) as follows:

- ``R_gripper2base, t_gripper2base`` = ``T_base_end`` (gripper = our ``end``),
- ``R_target2cam, t_target2cam`` = ``T_cam_board`` (target = our ``board``),
- ``R_cam2gripper, t_cam2gripper`` = ``X = T_end_cam``;
- robot-world: ``R_world2cam, t_world2cam`` = ``T_cam_board`` (world = our ``board``),
  ``R_base2gripper, t_base2gripper`` = ``inv(T_base_end)``, ``R_gripper2cam, t_gripper2cam``
  = ``inv(X)``, and ``R_base2world, t_base2world`` = ``inv(T_base_board)``, which the
  robot-world solvers estimate jointly with X.

OpenCV forms the motions between all pairs of stations it is given; that is valid here because
the board stays fixed for the whole dataset, not only within a group.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.checks import check_hand_eye, check_input_poses, check_motions_turn
from mmv.calibration.geometry import homogeneous, invert
from mmv.calibration.methods import method as registered
from mmv.calibration.methods import names
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

# Robot-world solvers find X and the board's pose in the base together (AX = ZB). Li's linear
# system is singular on a pan/tilt module's pure rotations (OpenCV raises "determinant(R) is
# null"): it is for arms.
ROBOT_WORLD_METHODS = names("robot_world")
OPENCV_METHODS = names("opencv") + ROBOT_WORLD_METHODS


def _flag(method: str) -> int:
    """OpenCV's flag of one of our method names (its own spelling, upper case)."""
    prefix = "CALIB_ROBOT_WORLD_HAND_EYE_" if method in ROBOT_WORLD_METHODS else \
        "CALIB_HAND_EYE_"
    return int(getattr(cv2, prefix + method.upper()))


def solve_opencv(T_base_end: list[Array], T_cam_board: list[Array], method: str,
                 advice: str | None = None) -> Array:
    """X = T_end_cam (4, 4) from station poses with one of OpenCV's solvers.

    Parameters
    ----------
    T_base_end : per station (4, 4), the end pose from the encoders.
    T_cam_board : per station (4, 4), the board pose seen by the camera.
    method : one of ``OPENCV_METHODS`` (the registry's opencv and robot-world families).
    advice : what a GeometryError should suggest (default: another method).

    Raises
    ------
    GeometryError : poses that are not rigid, motions about fewer than two axes, or a result
        that is not a rigid homogeneous (``calibration.checks.check_hand_eye``).
    """
    if registered(method).name not in OPENCV_METHODS:
        raise InputError(f"{method} is not one of OpenCV's methods; choose from "
                         f"{', '.join(OPENCV_METHODS)}")
    if len(T_base_end) != len(T_cam_board):
        raise InputError("T_base_end and T_cam_board must have one pose per station each")
    if len(T_base_end) < 3:
        raise GeometryError(
            f"{method} needs at least 3 stations with the board found, got {len(T_base_end)}"
        )
    check_input_poses(
        [(f"station {i} T_base_end", T) for i, T in enumerate(T_base_end)]
        + [(f"station {i} T_cam_board", T) for i, T in enumerate(T_cam_board)], method)
    # OpenCV answers degenerate motions with NaN, the identity or an arbitrary rotation (Horaud
    # on identical stations), so they are refused before it is called.
    check_motions_turn(list(T_base_end), method)
    R_gripper2base = [np.ascontiguousarray(T[:3, :3]) for T in T_base_end]
    t_gripper2base = [np.ascontiguousarray(T[:3, 3:4]) for T in T_base_end]
    R_target2cam = [np.ascontiguousarray(T[:3, :3]) for T in T_cam_board]
    t_target2cam = [np.ascontiguousarray(T[:3, 3:4]) for T in T_cam_board]
    # Tsai logs its failure to stderr and returns the identity; check_hand_eye reports it,
    # so OpenCV's own line is kept off the user's terminal.
    log_level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        if method in ROBOT_WORLD_METHODS:
            T_end_base = [invert(T) for T in T_base_end]
            _, _, R_gripper2cam, t_gripper2cam = cv2.calibrateRobotWorldHandEye(
                R_target2cam, t_target2cam,
                [np.ascontiguousarray(T[:3, :3]) for T in T_end_base],
                [np.ascontiguousarray(T[:3, 3:4]) for T in T_end_base],
                method=_flag(method))
            X = invert(homogeneous(R_gripper2cam, t_gripper2cam.ravel()))
        else:
            R_cam2gripper, t_cam2gripper = cv2.calibrateHandEye(
                R_gripper2base, t_gripper2base, R_target2cam, t_target2cam,
                method=_flag(method),
            )
            X = homogeneous(R_cam2gripper, t_cam2gripper.ravel())
    except cv2.error:
        # Some builds raise where others return NaN; both mean the same to the user.
        X = np.full((4, 4), np.nan)
    finally:
        cv2.utils.logging.setLogLevel(log_level)
    if advice is None and not registered(method).pure_rotations:
        advice = (f"{method.capitalize()} fails on pure rotations, as a pan/tilt module "
                  "makes; choose another method")
    return check_hand_eye(X, method, advice)
