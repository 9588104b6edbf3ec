"""Before the joint refinement: the PnP noise of the views, the screening of groups whose
motions disagree with the encoders, and the linear start (bm, lm or park) with its board pose.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel, project_with_jacobian
from mmv.calibration.geometry import (
    homogeneous,
    project_to_so3,
    rotation_angles,
    rotvec_of,
    skew,
)
from mmv.calibration.handeye import solve_paper
from mmv.calibration.opencv_handeye import solve_opencv
from mmv.calibration.results import GroupPoses
from mmv.calibration.stations import CornerStation, JointPrior, Rejection
from mmv.errors import GeometryError

Array = NDArray[np.float64]

# Screening before the refinement: |theta_B - theta_A| beyond this many standard deviations of
# the combined encoder and camera angle noise rejects the group.
SCREEN_SIGMAS = 4.0
# The linear start: the paper's bm when its screening keeps at least this many groups.
BM_MIN_GROUPS = 3


def pnp_covariance(T_cam_board: Array, p_board_mm: Array, camera: CameraModel,
                   sigma_px: float) -> Array:
    """(6, 6) covariance of a PnP pose: [omega (rad, left, cam frame), t (mm)].

    ``sigma^2 inv(J^T J)`` with J the reprojection Jacobian at the pose: ``d p_cam / d omega =
    -[R p]x``, ``d p_cam / d t = I``.
    """
    Rp = p_board_mm @ T_cam_board[:3, :3].T
    _, D = project_with_jacobian(Rp + T_cam_board[:3, 3], camera)
    J = np.concatenate([-D @ skew(Rp), D], axis=2).reshape(-1, 6)
    return sigma_px**2 * np.linalg.inv(J.T @ J)


def pnp_sigma_px(stations: Sequence[CornerStation], camera: CameraModel) -> float:
    """Corner sigma from the PnP residuals: the median over stations of
    ``sqrt(rss / (2M - 6))``; the median so that a blurred station does not set it.
    """
    from mmv.calibration.camera import project_from

    per = []
    for s in stations:
        r = project_from(s.T_cam_board, s.p_board_mm, camera) - s.q_px
        per.append(np.sqrt(np.sum(r**2) / max(2 * len(r) - 6, 1)))
    return float(np.median(per))


def _motion_angle_sigma(T_prev: Array, T_next: Array, is_pose: bool, prior: JointPrior) -> float:
    """1 sigma of the rotation angle of ``A = inv(T_prev) @ T_next`` from the reading errors.

    For pan/tilt, a pitch error of either station turns A about ``e_x`` (right) and a yaw
    error about ``R_prev^T e_y`` (left), so ``d theta = k . axis`` (k the axis of A).
    """
    R_A = T_prev[:3, :3].T @ T_next[:3, :3]
    if is_pose:
        return float(np.sqrt(2) * prior.rotation_rad)
    k = rotvec_of(R_A)
    k = k / max(np.linalg.norm(k), 1e-15)
    gx = k[0]
    gy = k @ (T_prev[:3, :3].T @ np.array([0.0, 1.0, 0.0]))
    return float(prior.angle_rad * np.sqrt(2 * gx**2 + 2 * gy**2))


def screen_stations(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
                    sigma_px: float) -> list[Rejection]:
    """Groups whose camera motion angles disagree with the end motion angles.

    The paper's invariant (angle of A_k = angle of B_k) with an interval that adds the camera's
    own angle noise to the encoders': ``|theta_B - theta_A| < SCREEN_SIGMAS * sqrt(var_A +
    var_B)``, ``var_B = k^T C_{k-1} k + k^T C_k k`` from the PnP covariances (left rotation
    blocks; k the axis of B). One rejection per failing group.
    """
    by_group: dict[int, dict[int, CornerStation]] = {}
    for s in stations:
        by_group.setdefault(s.group, {})[s.station] = s
    # A station's rotation variance along an axis; its PnP covariance serves both its motions.
    covariances: dict[int, Array] = {}

    def rotation_variance(s: CornerStation, k: Array) -> float:
        if id(s) not in covariances:
            covariances[id(s)] = pnp_covariance(s.T_cam_board, s.p_board_mm, camera,
                                                sigma_px)[:3, :3]
        return float(k @ covariances[id(s)] @ k)

    motions = [(g, k, members[k - 1], members[k]) for g, members in sorted(by_group.items())
               for k in sorted(members) if k - 1 in members]
    # Every motion's end and camera rotation angle, in two stacked conversions.
    R_B = [a.T_cam_board[:3, :3] @ b.T_cam_board[:3, :3].T for _, _, a, b in motions]
    theta_A = rotation_angles(np.array([a.T_base_end[:3, :3].T @ b.T_base_end[:3, :3]
                                        for _, _, a, b in motions]).reshape(-1, 3, 3))
    theta_B = rotation_angles(np.array(R_B).reshape(-1, 3, 3))
    bad: dict[int, list[str]] = {}
    for (g, k, a, b), R, t_A, t_B in zip(motions, R_B, theta_A, theta_B):
        kB = rotvec_of(R)
        kB = kB / max(np.linalg.norm(kB), 1e-15)
        var_B = sum(rotation_variance(s, kB) for s in (a, b))
        sd = np.hypot(_motion_angle_sigma(a.T_base_end, b.T_base_end,
                                          a.end_pose is not None, prior), np.sqrt(var_B))
        if abs(t_B - t_A) > SCREEN_SIGMAS * sd:
            bad.setdefault(g, []).append(
                f"motion {k - 1}->{k}: theta_B - theta_A = {np.degrees(t_B - t_A):+.4f} deg, "
                f"beyond +- {SCREEN_SIGMAS:g} x {np.degrees(sd):.4f} deg (encoder and camera "
                "angle noise)")
    return [Rejection(g, None, "screening", "; ".join(reasons)) for g, reasons in bad.items()]


def complete_groups(stations: Sequence[CornerStation], delta_rad: float) -> list[GroupPoses]:
    """GroupPoses of the groups whose stations 0..n-1 (n >= 3) are all present."""
    by_group: dict[int, dict[int, CornerStation]] = {}
    for s in stations:
        by_group.setdefault(s.group, {})[s.station] = s
    out = []
    for g, members in sorted(by_group.items()):
        n = len(members)
        if n >= 3 and sorted(members) == list(range(n)):
            ordered = [members[k] for k in range(n)]
            out.append(GroupPoses(g, tuple(s.T_base_end for s in ordered),
                                  tuple(s.T_cam_board for s in ordered), delta_rad))
    return out


def linear_start(stations: Sequence[CornerStation], delta_rad: float) -> tuple[Array, str]:
    """X (4, 4) to start from, and its method: bm if it keeps enough groups, else lm or park."""
    groups = complete_groups(stations, delta_rad)
    try:
        bm = solve_paper(groups, "bm")
        if len(bm.used_groups) >= BM_MIN_GROUPS:
            return bm.X, "bm"
    except GeometryError:
        pass
    if len(groups) >= 2:
        try:
            return solve_paper(groups, "lm").X, "lm"
        except GeometryError:
            pass
    return solve_opencv([s.T_base_end for s in stations],
                        [s.T_cam_board for s in stations], "park",
                        advice="give more groups (refine starts from park when bm and lm "
                               "find too few complete ones), or try method lm"), "park"


def board_from(stations: Sequence[CornerStation], X: Array) -> Array:
    """(4, 4) ``T_base_board``: the chordal mean of ``T_base_end_i @ X @ T_cam_board_i``."""
    Ts = [s.T_base_end @ X @ s.T_cam_board for s in stations]
    return homogeneous(project_to_so3(sum(T[:3, :3] for T in Ts)),
                       np.mean([T[:3, 3] for T in Ts], axis=0))


