"""Checks that a solver's input and output are rigid transforms, with errors that say what to try.

Every hand-eye solver (the paper's bm/lm/cm, OpenCV's five, refine) passes its result through
:func:`check_hand_eye`, so a NaN, a reflection or OpenCV's silent "no solution" becomes one
:class:`GeometryError` naming the method, never a wrong X or a traceback further on.
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import axis_angle_from_matrix
from mmv.errors import GeometryError

Array = NDArray[np.float64]

# A solver's rotation comes out of an SVD, a Rodrigues formula or a product of a few of them:
# orthonormal to ~1e-14. Anything further off is a solver that went wrong, not rounding.
RESULT_TOLERANCE = 1e-6
# Poses handed to a solver may be read from files printed with six digits (orthonormal to
# ~1e-5); the dataset reader projects those onto SO(3) and refuses beyond this.
INPUT_TOLERANCE = 1e-3

PAPER = ("bm", "lm", "cm")

_CORNERS_OR_POSES = ("the stations' corner orders or poses disagree (a board seen in another "
                     "corner order, an end pose that is not T_base_end)")


def orthonormality_error(R: Array) -> float:
    """max |R^T R - I| of a (3, 3) matrix (inf when it is not finite)."""
    R = np.asarray(R, dtype=float)
    if not np.all(np.isfinite(R)):
        return float("inf")
    return float(np.abs(R.T @ R - np.eye(3)).max())


def rigid_defect(T: Array, tolerance: float) -> str:
    """Why a (4, 4) matrix is not a rigid transform, or "" when it is one.

    Rigid: every entry finite, the rotation block orthonormal within ``tolerance`` (max
    |R^T R - I|) and its determinant +1 (not a reflection).
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        return f"shape {T.shape}, not (4, 4)"
    if not np.all(np.isfinite(T)):
        return "not finite (NaN or inf)"
    R = T[:3, :3]
    det = float(np.linalg.det(R))
    if det < 0:
        return f"a reflection (det {det:+.0f})"
    err = orthonormality_error(R)
    if err > tolerance:
        return f"not a rotation (max |R'R - I| = {err:.1e}, det {det:+.3f})"
    return ""


def _advice(method: str) -> str:
    if method in PAPER:
        return "try method refine (it screens stations one by one) or park"
    if method == "refine":
        return "try method lm or park to see whether the linear solvers agree"
    return "try method refine (it screens stations one by one) or bm"


def check_hand_eye(X: Array, method: str, advice: str | None = None) -> Array:
    """``X`` (4, 4) unchanged when it is a usable hand-eye result, else a GeometryError.

    Refused: non-finite entries, a rotation that is not orthonormal within RESULT_TOLERANCE,
    a reflection, and OpenCV's "no solution" value: an exact identity rotation with zero
    translation (``cv2.calibrateHandEye`` returns it when too few motions are informative,
    with only a log line; no real solver output lands on exactly 0 and 1 in every entry).

    Parameters
    ----------
    X : (4, 4) T_end_cam, the solver's result.
    method : the solver's name, for the message.
    advice : what to try instead; default a suggestion of another method.
    """
    advice = _advice(method) if advice is None else advice
    defect = rigid_defect(X, RESULT_TOLERANCE)
    if defect.startswith("not finite"):
        raise GeometryError(f"{method} returned no valid result (NaN or inf): it cannot solve "
                            f"these motions; {advice}")
    if defect.startswith("a reflection"):
        raise GeometryError(f"{method} returned {defect}: {_CORNERS_OR_POSES}; check the "
                            f"stations, or {advice}")
    if defect:
        raise GeometryError(f"{method} returned a matrix that is {defect}: the motions are "
                            f"too small or degenerate to determine X; {advice}")
    if np.array_equal(X[:3, :3], np.eye(3)) and not np.any(X[:3, 3]):
        raise GeometryError(f"{method} returned no solution (identity rotation, zero "
                            "translation): the motions are too small or degenerate; turn "
                            f"by larger angles about at least two different axes, or {advice}")
    return X


def check_input_poses(poses: Iterable[tuple[str, Array]], method: str) -> None:
    """GeometryError naming the first pose handed to ``method`` that is not rigid.

    ``poses`` yields (name, (4, 4)) pairs, e.g. ("group 1 station 2 T_cam_board", T). The
    tolerance is INPUT_TOLERANCE: rounding in a pose file is not the solver's problem.
    """
    for name, T in poses:
        defect = rigid_defect(T, INPUT_TOLERANCE)
        if defect:
            raise GeometryError(f"{method}: {name} is {defect}; check that station (a failed "
                                "pose solve, a mirrored board, an end pose in another "
                                "convention)")


# Below these the motions are degenerate to rounding, not merely poorly conditioned.
MIN_MOTION_RAD = 1e-6
MIN_AXIS_SPREAD = 1e-6  # sine of the angle between two motion axes


def check_motions_turn(T_base_end: list[Array], method: str) -> None:
    """GeometryError unless the end turns about at least two different axes.

    ``A X = X B`` fixes the rotation of X only from two motions about non-parallel axes;
    with fewer, OpenCV's solvers return NaN, the identity or an arbitrary rotation. The
    motions are those between consecutive stations, ``inv(T_base_end[k-1]) @ T_base_end[k]``.
    """
    axes = []
    for prev, cur in zip(T_base_end[:-1], T_base_end[1:]):
        axis, angle = axis_angle_from_matrix(prev[:3, :3].T @ cur[:3, :3])
        if angle > MIN_MOTION_RAD:
            axes.append(axis)
    spread = max((float(np.linalg.norm(np.cross(a, b))) for i, a in enumerate(axes)
                  for b in axes[i + 1:]), default=0.0)
    if spread <= MIN_AXIS_SPREAD:
        what = "does not turn between stations" if not axes else \
            "turns about a single axis only"
        raise GeometryError(f"{method} has no solution: the end {what}, so the motions are "
                            "degenerate; turn by clear angles about at least two different "
                            "axes (pitch and yaw)")
