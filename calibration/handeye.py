"""Hand-eye calibration of a pan/tilt module: motions, the paper's screening, least squares.

Implements ``docs/method.md`` (the paper restated with its typos fixed): motions (paper eq. 2),
screening (sec. 3.1, eqs. 24-29), rotation least squares (eqs. 30-32, plus the projection onto
SO(3) the paper leaves out) and translation least squares (eq. 33); and the paper's variants
CM, LM and BM (its Table 2). Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.checks import check_hand_eye, check_input_poses
from mmv.calibration.geometry import (
    axis_angle_from_matrix,
    homogeneous,
    invert,
    project_to_so3,
    rotation_angles,
)
from mmv.calibration.methods import names
from mmv.calibration.results import GroupPoses, GroupVerdict, HandEyeResult, Motion
from mmv.errors import GeometryError, InputError, ParameterError

Array = NDArray[np.float64]

PAPER_METHODS = names("paper")


def motions_of(group: GroupPoses) -> list[Motion]:
    """Motions between consecutive stations of a usable group (paper eq. 2)."""
    if group.T_cam_board is None:
        raise GeometryError(f"group {group.index} has no camera poses: {group.failure}")
    out = []
    for k in range(1, len(group.T_base_end)):
        A = invert(group.T_base_end[k - 1]) @ group.T_base_end[k]
        B = group.T_cam_board[k - 1] @ invert(group.T_cam_board[k])
        out.append(Motion(A, B))
    return out


def screen_angles(
    theta_A_rad: NDArray, theta_B_rad: NDArray, precision_rad: float
) -> tuple[bool, tuple[tuple[float, float], ...], str]:
    """The paper's test: every camera angle inside the open interval theta_A +- 2 delta.

    Returns ``(kept, intervals_deg, reason)``.
    """
    intervals = tuple(
        (float(np.degrees(a - 2 * precision_rad)), float(np.degrees(a + 2 * precision_rad)))
        for a in theta_A_rad
    )
    outside = [
        k for k, (a, b) in enumerate(zip(theta_A_rad, theta_B_rad))
        if not (a - 2 * precision_rad < b < a + 2 * precision_rad)
    ]
    if not outside:
        return True, intervals, "all camera angles inside theta_A +- 2 delta"
    parts = [
        f"theta_B{k + 1} = {np.degrees(theta_B_rad[k]):.4f} deg outside "
        f"({intervals[k][0]:.4f}, {intervals[k][1]:.4f})"
        for k in outside
    ]
    return False, intervals, "; ".join(parts)


# A robot's screening interval (end-pose stations): the declared precision is often a figure
# nobody chose (an import default), and an interval narrower than the motions' own spread
# screens out every group. The spread is estimated from theta_B - theta_A over every motion
# (median absolute deviation, robust to the outlying groups the screening is there to
# catch), from this many motions on; the interval theta_A +- 2 delta is then at least
# SPREAD_INTERVAL_SIGMAS of that spread.
MIN_SPREAD_MOTIONS = 6
SPREAD_INTERVAL_SIGMAS = 3.0
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class RobotScreening:
    """The screening's delta for end-pose stations, and where it came from.

    Attributes
    ----------
    delta_rad : the delta used; None when the motions were too few to screen.
    declared_rad : the dataset's ``rotation_precision_deg`` (or encoder resolution), rad.
    spread_rad : robust sigma of theta_B - theta_A over the motions, rad (None: too few).
    motions : how many motions of complete groups it was estimated from.
    """

    delta_rad: float | None
    declared_rad: float
    spread_rad: float | None
    motions: int

    @property
    def from_spread(self) -> bool:
        """Whether the motions' spread, not the declared precision, set the delta."""
        return self.delta_rad is not None and self.delta_rad > self.declared_rad


def motion_angle_differences(groups: list[GroupPoses]) -> Array:
    """theta_B - theta_A (rad) of every motion of the complete groups, in group order."""
    out = []
    for g in groups:
        if not g.usable:
            continue
        ms = motions_of(g)
        theta_A = rotation_angles(np.array([m.A[:3, :3] for m in ms]).reshape(-1, 3, 3))
        theta_B = rotation_angles(np.array([m.B[:3, :3] for m in ms]).reshape(-1, 3, 3))
        out.extend(np.asarray(theta_B) - np.asarray(theta_A))
    return np.asarray(out, dtype=np.float64)


def robot_screening(groups: list[GroupPoses], declared_rad: float) -> RobotScreening:
    """The delta that screens a robot's groups: the declared precision, widened to
    SPREAD_INTERVAL_SIGMAS of the motions' own spread where that is wider; None (not
    screened) on fewer than MIN_SPREAD_MOTIONS motions, whose spread says too little."""
    d = motion_angle_differences(groups)
    if d.size < MIN_SPREAD_MOTIONS:
        return RobotScreening(None, declared_rad, None, int(d.size))
    spread = MAD_TO_SIGMA * float(np.median(np.abs(d - np.median(d))))
    delta = max(declared_rad, SPREAD_INTERVAL_SIGMAS * spread / 2)
    return RobotScreening(delta, declared_rad, spread, int(d.size))


def inside_runs(group: GroupPoses, verdict: GroupVerdict) -> list[GroupPoses]:
    """The parts of a screened group that bm uses: the whole group when it is kept, else
    each run of two or more consecutive motions inside their intervals, as a group of its
    own stations (same index; :func:`inside_station_ranges` says which).

    A pan/tilt group has two motions, so a run is the whole group and the paper's verdict
    stands; a robot's long group is not lost to one motion outside (the rotation least
    squares pairs consecutive motions, so a run needs two).
    """
    if group.T_cam_board is None:
        return []
    boards = group.T_cam_board
    return [replace(group, T_base_end=group.T_base_end[a:b], T_cam_board=boards[a:b])
            for a, b in inside_station_ranges(group, verdict)]


def inside_station_ranges(group: GroupPoses, verdict: GroupVerdict) -> list[tuple[int, int]]:
    """The stations (start, stop) of each part of a group that bm uses (:func:`inside_runs`)."""
    if verdict.kept:
        return [(0, len(group.T_base_end))] if group.usable else []
    if not group.usable or verdict.theta_B_deg is None or not verdict.interval_deg:
        return []
    inside = [lo < b < hi for b, (lo, hi) in zip(verdict.theta_B_deg, verdict.interval_deg)]
    out, start = [], None
    for k, ok in enumerate([*inside, False]):
        if ok and start is None:
            start = k
        elif not ok and start is not None:
            if k - start >= 2:  # motions start..k-1: stations start..k
                out.append((start, k + 1))
            start = None
    return out


def screen_group(group: GroupPoses) -> GroupVerdict:
    """Screen one group with the paper's invariant: angle of A equals angle of B.

    A group whose ``precision_rad`` is infinite is not screened (kept, no interval): a
    robot's motions too few to estimate their spread (:func:`robot_screening`).
    """
    if not group.usable:
        n = len(group.T_base_end) - 1
        angles_A = tuple(float(np.degrees(a)) for a in rotation_angles(np.array(
            [(invert(group.T_base_end[k]) @ group.T_base_end[k + 1])[:3, :3]
             for k in range(n)]).reshape(-1, 3, 3)))
        return GroupVerdict(group.index, False, angles_A, None, (), group.failure)
    ms = motions_of(group)
    theta_A = rotation_angles(np.array([m.A[:3, :3] for m in ms]).reshape(-1, 3, 3))
    theta_B = rotation_angles(np.array([m.B[:3, :3] for m in ms]).reshape(-1, 3, 3))
    intervals: tuple[tuple[float, float], ...] = ()
    if np.isinf(group.precision_rad):
        kept, reason = True, "not screened: too few motions to estimate the robot's noise"
    else:
        kept, intervals, reason = screen_angles(theta_A, theta_B, group.precision_rad)
    return GroupVerdict(
        group.index, kept,
        tuple(float(v) for v in np.degrees(theta_A)),
        tuple(float(v) for v in np.degrees(theta_B)),
        intervals, reason,
    )


def _axis_triad(R1: Array, R2: Array) -> Array:
    """(3, 3) columns [k1, k2, k1 x k2] of two rotations' axes (paper eq. 30)."""
    k1, a1 = axis_angle_from_matrix(R1)
    k2, a2 = axis_angle_from_matrix(R2)
    triad = np.column_stack([k1, k2, np.cross(k1, k2)])
    if a1 < 1e-9 or a2 < 1e-9 or abs(np.linalg.det(triad)) < 1e-6:
        raise GeometryError(
            "two consecutive motions turn about (nearly) the same axis or not at all; "
            "each group must turn pitch and then yaw by a clear angle"
        )
    return triad


def solve_rotation_ls(groups: list[GroupPoses]) -> Array:
    """R_X from the axes of each consecutive pair of motions (paper eqs. 30-32).

    ``A~_i = R_X B~_i`` gives ``inv(B~_i) inv(R_X) = inv(A~_i)``; the stack is solved for
    inv(R_X) by linear least squares, inverted, and projected onto SO(3) by SVD (det +1).
    """
    lhs, rhs = [], []
    for g in groups:
        ms = motions_of(g)
        for m1, m2 in zip(ms[:-1], ms[1:]):
            A_t = _axis_triad(m1.A[:3, :3], m2.A[:3, :3])
            B_t = _axis_triad(m1.B[:3, :3], m2.B[:3, :3])
            lhs.append(np.linalg.inv(B_t))
            rhs.append(np.linalg.inv(A_t))
    if not lhs:
        raise GeometryError("the rotation needs at least one group with two motions")
    inv_R, *_ = np.linalg.lstsq(np.vstack(lhs), np.vstack(rhs), rcond=None)
    return project_to_so3(np.linalg.inv(inv_R))


def solve_translation_ls(groups: list[GroupPoses], R_X: Array) -> Array:
    """t_X (3,) mm from ``(I - R_A) t_X = t_A - R_X t_B`` over every motion (paper eq. 33)."""
    lhs, rhs = [], []
    for g in groups:
        for m in motions_of(g):
            lhs.append(np.eye(3) - m.A[:3, :3])
            rhs.append(m.A[:3, 3] - R_X @ m.B[:3, 3])
    M = np.vstack(lhs)
    sv = np.linalg.svd(M, compute_uv=False)
    if sv[-1] < 1e-6 * sv[0]:
        raise GeometryError(
            "the translation is not determined: the motions must turn about two different "
            "axes (pitch and yaw)"
        )
    t, *_ = np.linalg.lstsq(M, np.concatenate(rhs), rcond=None)
    return np.asarray(t, dtype=np.float64)


def solve_paper(
    groups: list[GroupPoses], method: str = "bm", group: int | None = None
) -> HandEyeResult:
    """The paper's variants (Table 2): ``bm`` screening then least squares, ``lm`` all groups,
    ``cm`` one group (``group``, a dataset index; default the first usable).
    """
    if method not in PAPER_METHODS:
        raise InputError(f"{method} is not one of the paper's methods; choose from "
                         f"{', '.join(PAPER_METHODS)}")
    check_input_poses(_named_poses(groups), method)
    verdicts = tuple(screen_group(g) for g in groups)
    usable = [g for g in groups if g.usable]
    if method == "bm":
        chosen = [run for g, v in zip(groups, verdicts) for run in inside_runs(g, v)]
        if not usable:
            raise GeometryError("bm needs at least one group with the board found in all its "
                                "stations, got none; park uses every view with the board")
        if not chosen:
            observed = "; ".join(
                f"group {v.index}: " + (
                    ", ".join(f"{b - a:+.4f}" for a, b in zip(v.theta_A_deg, v.theta_B_deg))
                    if v.theta_B_deg is not None else v.reason)
                for v in verdicts
            )
            two_delta = 2 * np.degrees(groups[0].precision_rad) if groups else float("nan")
            raise GeometryError(
                f"every group was screened out: the interval is theta_A +- {two_delta:.4f} "
                f"deg and the observed theta_B - theta_A (deg) are {observed}; "
                "try method lm (no screening)"
            )
    elif method == "lm":
        chosen = usable
        if not chosen:
            raise GeometryError("lm needs at least one group with the board found in all "
                                "its stations, got none")
    else:
        if group is None:
            if not usable:
                raise GeometryError("cm needs one usable group, got none")
            chosen = [usable[0]]
        else:
            match = [g for g in groups if g.index == group]
            if not match:
                raise ParameterError("group", group, "no such group: the dataset has groups "
                                     f"0..{len(groups) - 1}")
            if not match[0].usable:
                raise GeometryError(f"group {group} cannot be used: {match[0].failure}")
            chosen = match
    try:
        R = solve_rotation_ls(chosen)
        t = solve_translation_ls(chosen, R)
    except GeometryError as e:
        raise GeometryError(f"{method}: {e}") from None
    X = check_hand_eye(homogeneous(R, t), method)
    return HandEyeResult(method, X, tuple(dict.fromkeys(g.index for g in chosen)), verdicts)


def _named_poses(groups: list[GroupPoses]):
    """(name, (4, 4)) of every pose of the groups, for the input check."""
    for g in groups:
        yield from ((f"group {g.index} station {k} T_base_end", T)
                    for k, T in enumerate(g.T_base_end))
        yield from ((f"group {g.index} station {k} T_cam_board", T)
                    for k, T in enumerate(g.T_cam_board or ()))
