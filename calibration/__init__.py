"""Pure computation: geometry, corner detection, screening, hand-eye solvers, triangulation.

No files, no ports, no printing. Conventions: ``docs/conventions.md``.

The names a user calls are importable from here (``from mmv.calibration import
CameraModel, triangulate``); docs/python.md lists them. They are loaded on first use
(PEP 562): ``mmv --help`` imports :mod:`mmv.calibration.methods` through this package, and
neither it nor ``import mmv.calibration`` may load numpy or OpenCV.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mmv.calibration.board_pose import BoardPose, board_pose_from_corners
    from mmv.calibration.boards import Board
    from mmv.calibration.camera import CameraModel, project_from, undistort_exact
    from mmv.calibration.corners import (
        DEFAULT_DETECTOR,
        DETECTORS,
        CornerDetection,
        detect_corners,
    )
    from mmv.calibration.geometry import (
        T_base_end_from_angles,
        homogeneous,
        invert,
        matrix_from_quaternion_xyzw,
        matrix_from_rotvec,
        pitch_yaw_of,
        quaternion_xyzw,
        rot_x,
        rot_y,
        rot_z,
        rotation_angle,
        rotation_error_rad,
        rotvec_from_matrix,
        rpy_from_matrix,
        transform_points,
    )
    from mmv.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
    from mmv.calibration.measurement import BoardMeasurement, measure_triple
    from mmv.calibration.methods import DEFAULT_METHOD, METHOD_NAMES, Method
    from mmv.calibration.metrics import BoardMetrics, board_metrics
    from mmv.calibration.refine import refine_hand_eye
    from mmv.calibration.results import (
        GroupPoses,
        GroupVerdict,
        HandEyeResult,
        RefineResult,
        RobotNoise,
        StationFit,
    )
    from mmv.calibration.solve import solve_poses
    from mmv.calibration.stations import CornerStation, JointPrior, Rejection
    from mmv.calibration.triangulation import (
        PointErrors,
        TriangulationResult,
        point_errors,
        triangulate,
    )

# Each public name, by the module (in this package) that defines it.
_MODULES: dict[str, tuple[str, ...]] = {
    "boards": ("Board",),
    "camera": ("CameraModel", "project_from", "undistort_exact"),
    "corners": ("detect_corners", "CornerDetection", "DETECTORS", "DEFAULT_DETECTOR"),
    "board_pose": ("board_pose_from_corners", "BoardPose"),
    "intrinsics": ("calibrate_intrinsics", "IntrinsicsResult"),
    "methods": ("METHOD_NAMES", "DEFAULT_METHOD", "Method"),
    "solve": ("solve_poses",),
    "refine": ("refine_hand_eye",),
    "stations": ("CornerStation", "JointPrior", "Rejection"),
    "results": ("HandEyeResult", "RefineResult", "GroupPoses", "GroupVerdict", "StationFit",
                "RobotNoise"),
    "triangulation": ("triangulate", "TriangulationResult", "point_errors", "PointErrors"),
    "measurement": ("measure_triple", "BoardMeasurement"),
    "metrics": ("board_metrics", "BoardMetrics"),
    "geometry": ("T_base_end_from_angles", "homogeneous", "invert", "transform_points",
                 "rot_x", "rot_y", "rot_z", "matrix_from_rotvec", "rotvec_from_matrix",
                 "rotation_angle", "rotation_error_rad", "quaternion_xyzw",
                 "matrix_from_quaternion_xyzw", "rpy_from_matrix", "pitch_yaw_of"),
}
_EXPORTS: dict[str, str] = {name: module for module, names in _MODULES.items()
                            for name in names}

__all__ = [
    "Board",
    "CameraModel", "project_from", "undistort_exact",
    "detect_corners", "CornerDetection", "DETECTORS", "DEFAULT_DETECTOR",
    "board_pose_from_corners", "BoardPose",
    "calibrate_intrinsics", "IntrinsicsResult",
    "METHOD_NAMES", "DEFAULT_METHOD", "Method",
    "solve_poses",
    "refine_hand_eye",
    "CornerStation", "JointPrior", "Rejection",
    "HandEyeResult", "RefineResult", "GroupPoses", "GroupVerdict", "StationFit", "RobotNoise",
    "triangulate", "TriangulationResult", "point_errors", "PointErrors",
    "measure_triple", "BoardMeasurement",
    "board_metrics", "BoardMetrics",
    "T_base_end_from_angles", "homogeneous", "invert", "transform_points",
    "rot_x", "rot_y", "rot_z", "matrix_from_rotvec", "rotvec_from_matrix",
    "rotation_angle", "rotation_error_rad", "quaternion_xyzw",
    "matrix_from_quaternion_xyzw", "rpy_from_matrix", "pitch_yaw_of",
]


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (and kept here after)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names with the public ones not yet loaded."""
    return sorted({*globals(), *__all__})
