"""The one dispatcher of the pose-based hand-eye methods: a registry name
(:mod:`mmv.calibration.methods`) and station poses in, a checked :class:`HandEyeResult` out.

The refinement works on corners, not poses: :meth:`mmv.session.Session.solve` dispatches it.
"""

from __future__ import annotations

from mmv.calibration.checks import check_result_plausible
from mmv.calibration.handeye import inside_station_ranges, screen_group, solve_paper
from mmv.calibration.methods import method as registered
from mmv.calibration.opencv_handeye import solve_opencv
from mmv.calibration.results import GroupPoses, HandEyeResult
from mmv.errors import GeometryError, InputError


def solve_poses(groups: list[GroupPoses], method: str, group: int | None = None) -> HandEyeResult:
    """A pose-based method (the paper's or OpenCV's) on station poses.

    Parameters
    ----------
    groups : the groups with their end and board poses.
    method : a registry name other than ``refine``, which needs corners
        (:meth:`Session.solve`).
    group : for ``cm``, the dataset index of its group.
    """
    m = registered(method)
    if m.needs_corners:
        raise InputError(f"{method} works on the corners, not on board poses: solve it "
                         "through a Session")
    if m.family == "paper":
        result = solve_paper(groups, method, group)
        # bm may use only runs of a group (inside_station_ranges): those stations are judged.
        spans = {g.index: inside_station_ranges(g, v) if method == "bm" else
                 [(0, len(g.T_base_end))] for g, v in zip(groups, result.verdicts)}
        used = [(g.index, k, T_be, T_cb) for g in groups if g.index in result.used_groups
                for k, T_be, T_cb in g.found_stations()
                if any(a <= k < b for a, b in spans[g.index])]
    else:
        # OpenCV's solvers take absolute poses of one fixed board: every station with the
        # board found counts, whether or not the rest of its group did (the stations left
        # out are the dataset's refused views, named in the summary).
        used = [(g.index, k, T_be, T_cb) for g in groups for k, T_be, T_cb in g.found_stations()]
        if not used:
            raise GeometryError(f"{method} needs stations with the board found, got none")
        X = solve_opencv([u[2] for u in used], [u[3] for u in used], method)
        result = HandEyeResult(method, X, tuple(sorted({u[0] for u in used})),
                               tuple(screen_group(g) for g in groups))
    check_result_plausible(result.X, [u[2] for u in used], [u[3] for u in used], method,
                           [f"group {gi} station {k}" for gi, k, _, _ in used])
    return result
