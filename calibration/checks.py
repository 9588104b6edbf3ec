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

from mmv.calibration.geometry import cross, mean_pose, rotation_angles, rotvec_from_matrix
from mmv.calibration.methods import names
from mmv.errors import GeometryError

Array = NDArray[np.float64]

# A solver's rotation comes out of an SVD, a Rodrigues formula or a product of a few of them:
# orthonormal to ~1e-14. Anything further off is a solver that went wrong, not rounding.
RESULT_TOLERANCE = 1e-6
# Poses handed to a solver may be read from files printed with six digits (orthonormal to
# ~1e-5); the dataset reader projects those onto SO(3) and refuses beyond this.
INPUT_TOLERANCE = 1e-3

PAPER = names("paper")

_CORNERS_OR_POSES = ("the stations' corner orders or poses disagree (a board seen in another "
                     "corner order, an end pose that is not T_base_end)")


def orthonormality_error(R: Array) -> float:
    """The largest |R^T R - I| of a (3, 3) matrix (inf when it is not finite)."""
    R = np.asarray(R, dtype=float)
    if not np.all(np.isfinite(R)):
        return float("inf")
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries: inf, refused as such
        err = float(np.abs(R.T @ R - np.eye(3)).max())
    return err if np.isfinite(err) else float("inf")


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
    poses = list(poses)
    if _all_rigid([T for _, T in poses], INPUT_TOLERANCE):
        return
    for name, T in poses:
        defect = rigid_defect(T, INPUT_TOLERANCE)
        if defect:
            raise GeometryError(f"{method}: {name} is {defect}; check that station (a failed "
                                "pose solve, a mirrored board, an end pose in another "
                                "convention)")


def _all_rigid(Ts: list[Array], tolerance: float) -> bool:
    """Whether every (4, 4) of ``Ts`` is rigid with room to spare, checked as one stack.

    True only where :func:`rigid_defect` would find nothing in each: finite, det > 0, and
    orthonormal within half the tolerance (the stack's products may round otherwise than one
    matrix's, far below that margin). False sends the caller to the one-by-one check, which
    names the first defect.
    """
    if any(np.shape(T) != (4, 4) for T in Ts):
        return False
    S = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
    if not np.all(np.isfinite(S)):
        return False
    R = S[:, :3, :3]
    with np.errstate(over="ignore", invalid="ignore"):
        err = np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max(axis=(1, 2), initial=0.0)
    return bool(np.all(np.linalg.det(R) > 0) and np.all(err <= tolerance / 2))


# Below these the motions are degenerate to rounding, not merely poorly conditioned.
MIN_MOTION_RAD = 1e-6
MIN_AXIS_SPREAD = 1e-6  # sine of the angle between two motion axes


def check_motions_turn(T_base_end: list[Array], method: str) -> None:
    """GeometryError unless the end turns about at least two different axes.

    ``A X = X B`` fixes the rotation of X only from two motions about non-parallel axes;
    with fewer, OpenCV's solvers return NaN, the identity or an arbitrary rotation. The
    motions are those between consecutive stations, ``inv(T_base_end[k-1]) @ T_base_end[k]``.
    """
    E = np.asarray(T_base_end, float).reshape(-1, 4, 4)[:, :3, :3]
    rotvec = rotvec_from_matrix(E[:-1].transpose(0, 2, 1) @ E[1:])
    angle = np.linalg.norm(rotvec, axis=1)
    turns = angle > MIN_MOTION_RAD
    axes = rotvec[turns] / angle[turns, None]
    # The largest sine between two of the axes (a pair with itself gives 0).
    spread = float(np.max(np.linalg.norm(cross(axes[:, None], axes[None, :]), axis=2),
                          initial=0.0))
    if spread <= MIN_AXIS_SPREAD:
        what = "does not turn between stations" if not turns.any() else \
            "turns about a single axis only"
        raise GeometryError(f"{method} has no solution: the end {what}, so the motions are "
                            "degenerate; turn by clear angles about at least two different "
                            "axes (pitch and yaw)")


# A result's plausibility (check_result_plausible). The limits are far beyond any noise a rig
# gives (encoders of 0.036 deg, robots of 0.1 deg and 1 mm), so that they refuse a wrong
# answer and never a noisy one: a station agrees with X when the board pose it implies,
# T_view @ X @ T_cam_board, is within AGREE_DEG and AGREE_SHARE of the board's distance of the
# stations' mean.
AGREE_DEG = 2.0
AGREE_SHARE = 0.1
# Below this share of the stations agreeing (or fewer than MIN_AGREEING), X explains too
# little of the data to be reported.
MIN_AGREEING_SHARE = 0.5
MIN_AGREEING = 3


def check_result_plausible(X: Array, T_view: list[Array], T_cam_board: list[Array],
                           method: str, names: list[str] | None = None) -> None:
    """GeometryError unless X (4, 4) explains the stations it was solved from.

    Every station's implied board pose ``T_view_i @ X @ T_cam_board_i`` (docs/conventions.md,
    "Setups") is compared with their chordal mean: X must put the board in front of every
    camera (the mean board seen through X and the station's view, z > 0), and at least
    MIN_AGREEING_SHARE of the stations (and MIN_AGREEING) must agree with the mean within
    AGREE_DEG and AGREE_SHARE of the board's distance. A solver that converged on data it
    cannot explain (images swapped between stations, a broken station, degenerate motions)
    fails here instead of giving a confident wrong X.

    Parameters
    ----------
    X : (4, 4) the result, checked rigid already (:func:`check_hand_eye`).
    T_view : per station (4, 4), the view pose (``T_base_end``, or its inverse eye-to-hand).
    T_cam_board : per station (4, 4), the board pose the camera saw.
    method : the method's name, for the message.
    names : per station, its name in messages (default "station i").
    """
    n = len(T_view)
    if n == 0:
        return
    names = names or [f"station {i}" for i in range(n)]
    boards = [V @ X @ C for V, C in zip(T_view, T_cam_board)]
    B = mean_pose(boards)
    angles = rotation_angles(np.array([T[:3, :3] @ B[:3, :3].T for T in boards]))
    agree = 0
    for name, V, C, T, angle in zip(names, T_view, T_cam_board, boards, angles):
        seen = np.linalg.inv(V @ X) @ B
        if seen[2, 3] <= 0:
            raise GeometryError(f"{method}'s X puts the board behind the camera at {name} "
                                f"(z = {seen[2, 3]:.1f} mm): it does not fit the stations; "
                                f"{_advice(method)}")
        offset = float(np.linalg.norm(T[:3, 3] - B[:3, 3]))
        distance = float(np.linalg.norm(C[:3, 3]))
        agree += np.degrees(angle) <= AGREE_DEG and offset <= AGREE_SHARE * distance
    needed = max(MIN_AGREEING, int(np.ceil(MIN_AGREEING_SHARE * n)))
    if agree < min(needed, n):
        raise GeometryError(f"{method}'s X explains too few stations: {agree} of {n} agree "
                            f"on the board's pose (within {AGREE_DEG:g} deg and "
                            f"{AGREE_SHARE:.0%} of its distance), {min(needed, n)} are "
                            "needed; check that each station's image and pose belong "
                            f"together, or {_advice(method)}")


# The corner noise refine estimates against the detections' own PnP residual: a factor this
# far above it means the model does not describe the data (refine "fitted" by moving poses).
MAX_CORNER_SIGMA_RATIO = 20.0
MIN_CORNER_SIGMA_PX = 1.0


def check_corner_noise(corner_sigma_px: float, pnp_rms_px: float, method: str) -> None:
    """GeometryError when the corner noise a refinement estimated is not finite, or far above
    the PnP residual of the same detections (MAX_CORNER_SIGMA_RATIO times, and above
    MIN_CORNER_SIGMA_PX): its X and covariance would rest on residuals the noise model does
    not explain."""
    if not np.isfinite(corner_sigma_px) or corner_sigma_px < 0:
        raise GeometryError(f"{method}: the estimated corner noise is {corner_sigma_px}; the "
                            f"solve did not converge; {_advice(method)}")
    if corner_sigma_px > max(MAX_CORNER_SIGMA_RATIO * pnp_rms_px, MIN_CORNER_SIGMA_PX):
        raise GeometryError(f"{method}: the corner residuals ({corner_sigma_px:.2f} px) are "
                            f"far above the detections' own PnP residual ({pnp_rms_px:.2f} "
                            "px): the stations and X disagree; check the stations' images "
                            f"and poses, or {_advice(method)}")
