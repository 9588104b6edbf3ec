"""Joint MAP refinement of the hand-eye transform over every corner of every station.

The paper stops at linear least squares (``docs/method.md``, "Beyond the paper"). This module
solves the statistically right problem (issue 5): one maximum a posteriori estimate of

- ``X = T_end_cam`` (6 unknowns),
- ``T_base_board`` (6 unknowns; the board does not move during a session),
- each station's true joint angles (pitch, yaw), or, for ``end_pose`` stations of other robots,
  a 6-DOF correction of the measured ``T_base_end``,

from the residuals

- ``(q_ij(params) - q_obs_ij) / sigma`` for every corner j of station i, with
  ``q_ij = project(inv(X) @ inv(T_base_end_i) @ T_base_board @ p_board_j)`` through the camera
  model with its lens distortion, ``sigma`` the corner noise (estimated from the data);
- ``(theta_i - theta_encoder_i) / sigma_theta`` per joint angle, with
  ``sigma_theta = sqrt(delta^2 / 12 + motion_precision^2)``: a reading quantised to ``delta`` is
  uniform within +- delta/2; for ``end_pose`` stations ``xi_i / (sigma_rot, sigma_t)``.

Parametrisation (also of the covariance): rotations are perturbed on the LEFT,
``R = Exp(omega) @ R_ref`` (``omega`` a rotation vector in rad, expressed in the frame the
rotation maps into: ``end`` for X, ``base`` for the board and the end poses), translations
additively in mm. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import block_diag
from scipy.optimize import least_squares

from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import check_hand_eye, check_input_poses, check_motions_turn
from mmv.calibration.geometry import (
    invert,
    matrix_from_rotvec,
    project_to_so3,
    rot_x,
    rot_y,
    rotation_angle,
    t_base_end,
    transform,
)
from mmv.calibration.handeye import GroupPoses, HandEyeResult, solve_paper
from mmv.calibration.noise_levels import (
    Levels,
    LinearisedRows,
    estimate_levels,
    fold_steps,
    level_uncertainty,
)
from mmv.calibration.opencv_handeye import solve_opencv
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

# Robust loss: Huber at 3 sigma. Inside the threshold it is exactly the quadratic, so a
# noise-free (or Gaussian, 99.7% of residuals) problem is solved unchanged; soft_l1 would
# down-weight every residual a little and lose efficiency against the bound.
HUBER_SIGMAS = 3.0
# The corner noise is estimated from the data; on noise-free data it tends to zero, so the
# whitening keeps a floor, and the Huber threshold a larger one (a threshold of micro-pixels
# would make the first steps from the linear start pure L1).
SIGMA_FLOOR_PX = 1e-6
HUBER_FLOOR_PX = 0.01
# Screening before the refinement: |theta_B - theta_A| beyond this many standard deviations of
# the combined encoder and camera angle noise rejects the group.
SCREEN_SIGMAS = 4.0
# After the refinement: a joint angle this many prior sigmas from its reading is a slip; a
# station whose corner chi-square has a Bonferroni-corrected p below this is an outlier.
ANGLE_REJECT_SIGMAS = 5.0
CORNER_REJECT_P = 1e-3
# ... and whose RMS is also this many times the corner sigma: the chi-square alone flags the
# small systematic errors of real detectors (a few hundredths of a pixel), which are data.
# At 3x, a clean rendered session (make demo's) lost a good station at 3.0x its noise; a
# blurred board in the benchmark stands at 10x.
CORNER_REJECT_RATIO = 4.0
# The linear start: the paper's bm when its screening keeps at least this many groups.
BM_MIN_GROUPS = 3


@dataclass(frozen=True)
class CornerStation:
    """One station as the refinement sees it.

    Attributes
    ----------
    group, station : position in the dataset (group index, station index within the group).
    q_px : (M, 2) detected corners, pixels.
    p_board_mm : (M, 3) the same corners in ``board``, mm (a partly hidden board gives fewer).
    encoder_rad : (2,) pitch and yaw readings, rad; None for an ``end_pose`` station.
    end_pose : (4, 4) measured ``T_base_end`` of other robots; None for a pan/tilt station.
    T_cam_board : (4, 4) PnP pose of the board, for the screening and the linear start.
    inverted_reading : ``end_pose`` is the inverse of what the robot read (eye-to-hand: the
        view pose ``T_end_base``); the robot's noise is then carried through the inversion
        into the prior (:func:`pose_prior_whitening`).
    """

    group: int
    station: int
    q_px: Array
    p_board_mm: Array
    encoder_rad: Array | None
    end_pose: Array | None
    T_cam_board: Array
    inverted_reading: bool = False

    def __post_init__(self) -> None:
        if (self.encoder_rad is None) == (self.end_pose is None):
            raise InputError(f"group {self.group} station {self.station}: give exactly one of "
                             "encoder_rad and end_pose")
        q = np.asarray(self.q_px, float).reshape(-1, 2)
        p = np.asarray(self.p_board_mm, float).reshape(-1, 3)
        if len(q) != len(p) or len(q) < 4:
            raise InputError(f"group {self.group} station {self.station}: q_px and p_board_mm "
                             f"need the same number (>= 4) of corners, got {len(q)}, {len(p)}")
        object.__setattr__(self, "q_px", q)
        object.__setattr__(self, "p_board_mm", p)

    @property
    def T_base_end(self) -> Array:
        """(4, 4) ``T_base_end`` from the readings (paper eq. 4) or the robot."""
        if self.end_pose is not None:
            return self.end_pose
        return t_base_end(*self.encoder_rad)


@dataclass(frozen=True)
class JointPrior:
    """How far a station's true pose may be from its reading (1 sigma).

    Attributes
    ----------
    angle_rad : per joint angle, ``sqrt(delta^2 / 12 + motion_precision^2)``.
    rotation_rad : per axis, for ``end_pose`` stations (the robot's rotation precision).
    translation_mm : per axis, for ``end_pose`` stations.
    screen_delta_rad : the paper's delta (encoder resolution or rotation precision), for bm.
    """

    angle_rad: float
    rotation_rad: float
    translation_mm: float
    screen_delta_rad: float

    @classmethod
    def from_platform(cls, encoder_resolution_deg: float | None,
                      motion_precision_deg: float = 0.0,
                      rotation_precision_deg: float | None = None,
                      translation_precision_mm: float = 0.1) -> JointPrior:
        """The prior of docs/formats.md's ``platform`` fields (degrees in, radians kept)."""
        delta = encoder_resolution_deg if encoder_resolution_deg is not None else \
            rotation_precision_deg
        if delta is None or delta <= 0:
            raise InputError("refine needs platform.encoder_resolution_deg (or "
                             "rotation_precision_deg) > 0 for the joint-angle prior")
        angle = np.radians(np.sqrt(delta**2 / 12 + motion_precision_deg**2))
        rot = np.radians(rotation_precision_deg) if rotation_precision_deg else angle
        return cls(float(angle), float(rot), float(translation_precision_mm),
                   float(np.radians(delta)))


@dataclass(frozen=True)
class Rejection:
    """Data the refinement left out, and why. ``station`` is None for a whole group."""

    group: int
    station: int | None
    stage: str  # "screening" (before) or "residuals" (after the refinement)
    reason: str


@dataclass(frozen=True)
class StationFit:
    """One used station at the solution.

    residual_rms_px : RMS over its corners of the reprojection error, pixels.
    angles_rad : (2,) corrected pitch and yaw (None for end_pose stations).
    T_base_end : (4, 4) corrected end pose.
    """

    group: int
    station: int
    residual_rms_px: float
    angles_rad: Array | None
    T_base_end: Array


@dataclass(frozen=True)
class RobotNoise:
    """The robot's pose noise as the refinement estimated it (end-pose stations), 1 sigma per
    axis, with the spread of each estimate and the platform figures it started from."""

    rotation_deg: float
    translation_mm: float
    rotation_spread_deg: float
    translation_spread_mm: float
    start_rotation_deg: float
    start_translation_mm: float


@dataclass(frozen=True)
class RefineResult:
    """The joint refinement's answer.

    Attributes
    ----------
    X : (4, 4) ``T_end_cam``.
    T_base_board : (4, 4).
    covariance : (6, 6) of X: [omega (rad, left perturbation, end frame), t (mm)], the
        reported one: ``model_covariance`` times ``inflation``.
    sigma_rotation_deg, sigma_translation_mm : (3,) each, 1 sigma per axis of ``covariance``.
    corner_sigma_px : the corner noise estimated from the residuals,
        ``sqrt(sum r^2 / (N - trace H))`` with H the hat matrix of the corner rows.
    stations : every used station at the solution.
    start_method : the linear solution the refinement started from (bm, lm or park).
    rejections : every group and station left out, with its reason.
    cost : final robust MAP cost, :func:`map_cost` at the solution and ``corner_sigma_px``.
    robot_noise : the estimated pose noise of end-pose stations (None for pan/tilt stations).
    """

    X: Array
    T_base_board: Array
    covariance: Array
    sigma_rotation_deg: Array
    sigma_translation_mm: Array
    corner_sigma_px: float
    stations: tuple[StationFit, ...]
    start_method: str
    rejections: tuple[Rejection, ...]
    cost: float
    robot_noise: RobotNoise | None = None
    # The Gauss-Newton normal matrix's ``inv(J^T J)`` at the solution, residuals whitened by
    # the estimated noise levels (the X block of the full inverse: marginal over the board
    # and the station poses), and the factor the stations' scatter widened it by
    # (:func:`station_jackknife`; 1: the noise model explains them).
    model_covariance: Array | None = None
    inflation: float = 1.0

    @property
    def used_groups(self) -> tuple[int, ...]:
        return tuple(sorted({s.group for s in self.stations}))


def skew(v: Array) -> Array:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors: ``skew(a) @ b = a x b``."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def left_jacobian(phi: Array) -> Array:
    """(3, 3) left Jacobian of SO(3): ``Exp(phi + d) ~= Exp(J_l(phi) d) @ Exp(phi)``."""
    theta = float(np.linalg.norm(phi))
    P = skew(phi)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * P
    return (np.eye(3) + (1 - np.cos(theta)) / theta**2 * P
            + (theta - np.sin(theta)) / theta**3 * P @ P)


def rotvec_of(R: Array) -> Array:
    """(3,) rotation vector (rad) of a (3, 3) rotation (OpenCV's Rodrigues: this runs per
    station per iteration, where scipy's Rotation costs a hundred times more).
    """
    return cv2.Rodrigues(np.ascontiguousarray(R, dtype=float))[0].ravel()


def pitch_yaw_of(R_base_end: Array) -> Array:
    """(2,) pitch and yaw (rad) of ``R = Rot_y(yaw) @ Rot_x(pitch)`` (paper eq. 4)."""
    return np.array([np.arctan2(-R_base_end[1, 2], R_base_end[1, 1]),
                     np.arctan2(-R_base_end[2, 0], R_base_end[0, 0])])


def project_with_jacobian(p_cam_mm: Array, camera: CameraModel) -> tuple[Array, Array]:
    """Pixels (P, 2) of (P, 3) cam-frame points and ``d q / d p_cam`` (P, 2, 3), px/mm.

    Projecting with a zero pose makes OpenCV's Jacobian with respect to tvec exactly the
    derivative with respect to the point, distortion included.
    """
    p = np.ascontiguousarray(p_cam_mm.reshape(-1, 3))
    q, jac = cv2.projectPoints(p, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    return q.reshape(-1, 2), jac[:, 3:6].reshape(-1, 2, 3)


class MapProblem:
    """The MAP residuals and their analytic Jacobian for a fixed set of stations.

    The unknown vector ``z`` is ``[omega_X, t_X - t_X_ref, phi_B, t_B - t_B_ref, s_0, s_1, ...]``
    with ``R_X = Exp(omega_X) @ R_X_ref``, ``R_B = Exp(phi_B) @ R_B_ref`` (left perturbations)
    and per station either ``s_i = (pitch, yaw)`` (rad, absolute) or ``s_i = (rho, kappa)``,
    ``T_base_end = [Exp(rho) @ R_meas, t_meas + kappa]``.

    Each station's corners depend only on the 12 shared unknowns and on its own ``s_i``: the
    Jacobian is block-sparse (two dense columns blocks plus one small block per station).
    """

    def __init__(self, stations: Sequence[CornerStation], camera: CameraModel,
                 prior: JointPrior, X_ref: Array, B_ref: Array):
        self.stations = list(stations)
        self.camera = camera
        self.prior = prior
        self.X_ref = X_ref
        self.B_ref = B_ref
        S = len(self.stations)
        self.is_pose = np.array([s.end_pose is not None for s in self.stations], bool)
        sizes = np.where(self.is_pose, 6, 2)
        self.col0 = 12 + np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.n_params = 12 + int(sizes.sum())
        counts = np.array([len(s.q_px) for s in self.stations])
        self.sid = np.repeat(np.arange(S), counts)
        self.p_board = np.concatenate([s.p_board_mm for s in self.stations])
        self.q_obs = np.concatenate([s.q_px for s in self.stations])
        self.n_corner_rows = 2 * len(self.sid)
        self.n_rows = self.n_corner_rows + int(sizes.sum())
        self.prior_sigma = np.concatenate([
            [prior.rotation_rad] * 3 + [prior.translation_mm] * 3 if p else
            [prior.angle_rad] * 2 for p in self.is_pose])
        # Whitening of each station's prior rows: diag(1 / sigma), or for an inverted
        # reading the inverse Cholesky factor of the noise carried through the inversion.
        self.prior_whitening = block_diag(*[
            pose_prior_whitening(s.end_pose, prior) if s.inverted_reading else
            np.diag(1.0 / np.array([prior.rotation_rad] * 3 + [prior.translation_mm] * 3
                                   if p else [prior.angle_rad] * 2))
            for s, p in zip(self.stations, self.is_pose)])
        self.readings = [np.zeros(6) if p else s.encoder_rad
                         for s, p in zip(self.stations, self.is_pose)]

    def z_from(self, X: Array, B: Array, T_base_end: Sequence[Array]) -> Array:
        """The unknown vector of given poses: X, ``T_base_board`` and each station's end pose."""
        z = np.zeros(self.n_params)
        z[0:3] = rotvec_of(X[:3, :3] @ self.X_ref[:3, :3].T)
        z[3:6] = X[:3, 3] - self.X_ref[:3, 3]
        z[6:9] = rotvec_of(B[:3, :3] @ self.B_ref[:3, :3].T)
        z[9:12] = B[:3, 3] - self.B_ref[:3, 3]
        for i, (st, T) in enumerate(zip(self.stations, T_base_end)):
            c = self.col0[i]
            if self.is_pose[i]:
                z[c:c + 3] = rotvec_of(T[:3, :3] @ st.end_pose[:3, :3].T)
                z[c + 3:c + 6] = T[:3, 3] - st.end_pose[:3, 3]
            else:
                z[c:c + 2] = pitch_yaw_of(T[:3, :3])
        return z

    def z_start(self, X: Array, B: Array) -> Array:
        """The unknown vector at X, B and every station at its reading."""
        return self.z_from(X, B, [s.T_base_end for s in self.stations])

    def poses(self, z: Array) -> tuple[Array, Array, list[Array]]:
        """X (4, 4), ``T_base_board`` (4, 4) and each station's ``T_base_end`` at ``z``."""
        X = transform(matrix_from_rotvec(z[0:3]) @ self.X_ref[:3, :3],
                      self.X_ref[:3, 3] + z[3:6])
        B = transform(matrix_from_rotvec(z[6:9]) @ self.B_ref[:3, :3],
                      self.B_ref[:3, 3] + z[9:12])
        ends = []
        for i, st in enumerate(self.stations):
            c = self.col0[i]
            if self.is_pose[i]:
                ends.append(transform(matrix_from_rotvec(z[c:c + 3]) @ st.end_pose[:3, :3],
                                      st.end_pose[:3, 3] + z[c + 3:c + 6]))
            else:
                ends.append(t_base_end(z[c], z[c + 1]))
        return X, B, ends

    def corner_residuals_px(self, z: Array) -> Array:
        """(P, 2) reprojection errors ``q(z) - q_obs``, pixels, unweighted."""
        return self.evaluate(z, 1.0, jacobian=False)[0][: self.n_corner_rows].reshape(-1, 2)

    def evaluate(self, z: Array, sigma_px: float,
                 jacobian: bool = True) -> tuple[Array, Array | None]:
        """Whitened residuals (n_rows,) and their Jacobian (n_rows, n_params) at ``z``.

        Derivatives of ``p_cam = R_X^T (R_be^T (R_B p + t_B - t_be) - t_X)``, with
        ``v = p_end - t_X``: ``d/d omega_X = R_X^T [v]x J_l``, ``d/d t_X = -R_X^T``,
        ``d/d phi_B = -R_X^T R_be^T [R_B p]x J_l``, ``d/d t_B = R_X^T R_be^T``,
        ``d p_end / d pitch = -e_x x p_end``, ``d p_end / d yaw = -Rx^T (e_y x Ry^T w)``,
        ``d p_end / d rho = R_be^T [w]x J_l``, ``d p_end / d kappa = -R_be^T``
        (``w = p_base - t_be``), each chained with the projection's ``d q / d p_cam``.
        """
        X, B, ends = self.poses(z)
        R_X, t_X, R_B, t_B = X[:3, :3], X[:3, 3], B[:3, :3], B[:3, 3]
        R_be = np.stack([T[:3, :3] for T in ends])[self.sid]
        t_be = np.stack([T[:3, 3] for T in ends])[self.sid]
        Rp = self.p_board @ R_B.T
        w = Rp + t_B - t_be
        p_end = np.einsum("pji,pj->pi", R_be, w)
        v = p_end - t_X
        q, D = project_with_jacobian(v @ R_X, self.camera)
        r = np.empty(self.n_rows)
        r[: self.n_corner_rows] = ((q - self.q_obs) / sigma_px).ravel()
        s_vals = np.concatenate([z[c:c + (6 if p else 2)]
                                 for c, p in zip(self.col0, self.is_pose)])
        readings = np.concatenate(self.readings)
        r[self.n_corner_rows:] = self.prior_whitening @ (s_vals - readings)
        if not jacobian:
            return r, None

        J = np.zeros((self.n_rows, self.n_params))
        Jc = J[: self.n_corner_rows].reshape(-1, 2, self.n_params)
        G = D @ R_X.T  # d q / d p_end
        H = np.einsum("pij,pkj->pik", G, R_be)  # d q / d p_base
        Jc[:, :, 0:3] = G @ skew(v) @ left_jacobian(z[0:3])
        Jc[:, :, 3:6] = -G
        Jc[:, :, 6:9] = -H @ skew(Rp) @ left_jacobian(z[6:9])
        Jc[:, :, 9:12] = H
        pts = np.arange(len(self.sid))
        col = self.col0[self.sid]
        angle_pts = pts[~self.is_pose[self.sid]]
        if angle_pts.size:
            ex, ey = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
            pe = p_end[angle_pts]
            d_pitch = -np.cross(ex, pe)
            cols = self.col0[~self.is_pose]
            Ry_st = np.zeros((self.is_pose.size, 3, 3))
            Rx_st = np.zeros((self.is_pose.size, 3, 3))
            Ry_st[~self.is_pose] = [rot_y(a) for a in z[cols + 1]]
            Rx_st[~self.is_pose] = [rot_x(a) for a in z[cols]]
            Ry, Rx = Ry_st[self.sid[angle_pts]], Rx_st[self.sid[angle_pts]]
            u = np.einsum("pji,pj->pi", Ry, w[angle_pts])  # Ry^T w
            d_yaw = -np.einsum("pji,pj->pi", Rx, np.cross(ey, u))
            Jc[angle_pts, :, col[angle_pts]] = np.einsum("pij,pj->pi", G[angle_pts], d_pitch)
            Jc[angle_pts, :, col[angle_pts] + 1] = np.einsum("pij,pj->pi", G[angle_pts], d_yaw)
        for i in np.flatnonzero(self.is_pose):
            c = self.col0[i]
            m = self.sid == i
            Jl = left_jacobian(z[c:c + 3])
            Jc[m, :, c:c + 3] = G[m] @ np.einsum("pji,pjk->pik", R_be[m], skew(w[m])) @ Jl
            Jc[m, :, c + 3:c + 6] = -H[m]
        J[: self.n_corner_rows] /= sigma_px
        prior_rows = np.arange(self.n_corner_rows, self.n_rows)
        prior_cols = np.concatenate([np.arange(c, c + (6 if p else 2))
                                     for c, p in zip(self.col0, self.is_pose)])
        J[np.ix_(prior_rows, prior_cols)] = self.prior_whitening
        return r, J

    def linearised_rows(self, z: Array, sigma_px: float) -> LinearisedRows:
        """The problem linearised at ``z`` in raw units, by kind of row, with the robust
        weights at the levels it was solved at (for :mod:`mmv.calibration.noise_levels`)."""
        r, J = self.evaluate(z, sigma_px)
        w = np.minimum(1.0, huber_thresholds(self, sigma_px) / np.maximum(np.abs(r), 1e-300))
        nc = self.n_corner_rows
        sizes = np.where(self.is_pose, 6, 2)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        cols, errs, weights, maps, fixed = [], [], [], [], []
        for i, st in enumerate(self.stations):
            c, k = self.col0[i], sizes[i]
            cols.append(np.arange(c, c + k))
            errs.append(z[c:c + k] - self.readings[i])
            weights.append(w[nc + starts[i]:nc + starts[i] + k])
            if self.is_pose[i]:
                maps.append(reading_noise_map(st.end_pose) if st.inverted_reading
                            else np.eye(6))
                fixed.append(None)
            else:
                maps.append(None)
                fixed.append(np.full(2, self.prior.angle_rad))
        return LinearisedRows.from_jacobian(r[:nc] * sigma_px, J[:nc] * sigma_px, w[:nc],
                                            np.repeat(self.sid, 2), cols, errs, weights, maps,
                                            fixed)

    def sparsity(self) -> Array:
        """(n_rows, n_params) bool: which unknowns each residual depends on."""
        A = np.zeros((self.n_rows, self.n_params), bool)
        Ac = A[: self.n_corner_rows].reshape(-1, 2, self.n_params)
        Ac[:, :, :12] = True
        for i, (c, p) in enumerate(zip(self.col0, self.is_pose)):
            Ac[self.sid == i, :, c:c + (6 if p else 2)] = True
        prior_cols = np.concatenate([np.arange(c, c + (6 if p else 2))
                                     for c, p in zip(self.col0, self.is_pose)])
        A[np.arange(self.n_corner_rows, self.n_rows), prior_cols] = True
        return A


def reading_noise_map(T_view: Array) -> Array:
    """(6, 6) first-order map of a reading's noise onto the pose of its inverse.

    The robot reads ``T_read = inv(T_view)`` with noise ``(rho, kappa)``, ``R = Exp(rho)
    R_read``, ``t = t_read + kappa``. The inverse moves by ``rho_v = -R_read^T rho`` and
    ``kappa_v = -R_read^T kappa - R_read^T [t_read]x rho``: ``M = d(rho_v, kappa_v) /
    d(rho, kappa)``, and the view pose's noise covariance is ``M S M^T``.
    """
    T_read = invert(T_view)
    Rt = T_read[:3, :3].T
    M = np.zeros((6, 6))
    M[:3, :3] = -Rt
    M[3:, :3] = -Rt @ skew(T_read[:3, 3])
    M[3:, 3:] = -Rt
    return M


def pose_prior_whitening(T_view: Array, prior: JointPrior) -> Array:
    """(6, 6) whitening of the prior of a view pose ``T_view = inv(T_read)`` (eye-to-hand):
    the inverse Cholesky factor of ``M S M^T`` (:func:`reading_noise_map`), ``S`` the
    reading's noise, ``rotation_rad`` and ``translation_mm`` per axis."""
    M = reading_noise_map(T_view)
    S = np.diag([prior.rotation_rad**2] * 3 + [prior.translation_mm**2] * 3)
    return np.linalg.inv(np.linalg.cholesky(M @ S @ M.T))


def _huber(thresholds: Array):
    """scipy ``loss`` callable: Huber with a threshold per (whitened) residual.

    Corner rows and prior rows are whitened by different sigmas, so each gets its own
    threshold of HUBER_SIGMAS in its own units. Returns rho, rho', rho'' of ``z = f^2``.
    """
    c2 = thresholds**2

    def loss(zsq: Array) -> Array:
        out = np.empty((3, zsq.size))
        inside = zsq <= c2
        root = np.sqrt(np.where(inside, 1.0, zsq))
        out[0] = np.where(inside, zsq, 2 * thresholds * root - c2)
        out[1] = np.where(inside, 1.0, thresholds / root)
        out[2] = np.where(inside, 0.0, -thresholds / (2 * root**3))
        return out

    return loss


def huber_thresholds(problem: MapProblem, sigma_px: float) -> Array:
    """(n_rows,) Huber threshold of each whitened residual: 3 sigma in its own units."""
    return np.concatenate([
        np.full(problem.n_corner_rows, HUBER_SIGMAS * max(sigma_px, HUBER_FLOOR_PX) / sigma_px),
        np.full(problem.n_rows - problem.n_corner_rows, HUBER_SIGMAS)])


def map_cost(problem: MapProblem, z: Array, sigma_px: float) -> float:
    """The robust MAP cost the refinement minimises: ``0.5 * sum rho(r_i^2)`` (scipy's)."""
    r, _ = problem.evaluate(z, sigma_px, jacobian=False)
    return 0.5 * float(np.sum(_huber(huber_thresholds(problem, sigma_px))(r**2)[0]))


@dataclass(frozen=True)
class _Solution:
    problem: MapProblem
    z: Array
    sigma_px: float
    J: Array  # whitened, at z
    covariance: Array  # full inverse of J^T J
    leverage: Array  # hat-matrix diagonal per row
    cost: float
    levels: Levels | None = None  # the estimated noise levels, where the robot's are


def _solve_fixed_sigma(problem: MapProblem, z0: Array, sigma_px: float) -> Array:
    """The MAP estimate for a given corner sigma (scipy trf, robust Huber loss)."""
    thresholds = huber_thresholds(problem, sigma_px)
    cache: dict = {}

    def both(z):
        key = z.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = problem.evaluate(z, sigma_px)
        return cache[key]

    # The analytic Jacobian is assembled dense: the problem has at most a few hundred
    # unknowns, where the exact (SVD) trust-region step is both faster and more precise than
    # lsmr on a sparse matrix; ``MapProblem.sparsity`` documents the block structure.
    sol = least_squares(lambda z: both(z)[0], z0, jac=lambda z: both(z)[1], method="trf",
                        loss=_huber(thresholds), x_scale="jac", ftol=1e-13, xtol=1e-13,
                        gtol=1e-13, max_nfev=200)
    return sol.x


def _linearise(problem: MapProblem, z: Array, sigma_px: float) -> _Solution:
    """Jacobian, covariance ``inv(J^T J)`` and hat-matrix diagonal at ``z``."""
    _, J = problem.evaluate(z, sigma_px)
    if not np.all(np.isfinite(J)):
        raise GeometryError("refine returned no valid result (the solve diverged to NaN or "
                            "inf): try --method lm or park to see whether the linear solvers "
                            "agree")
    # Through the SVD of J rather than inverting J^T J: the common joint-angle offset is fixed
    # by the priors alone, so J^T J can be far worse conditioned than J.
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    if s[-1] <= 1e-12 * s[0]:
        raise GeometryError("the refinement is not determined: the stations must turn about "
                            "two different axes (pitch and yaw) with the board in view")
    C = (Vt.T / s**2) @ Vt
    leverage = np.einsum("ij,jk,ik->i", J, C, J)
    return _Solution(problem, z, sigma_px, J, C, leverage, map_cost(problem, z, sigma_px))


def _sigma_estimate(sol: _Solution) -> float:
    """Corner sigma ``sqrt(sum r^2 / (N - trace H_corners))``, pixels."""
    r_px = sol.problem.corner_residuals_px(sol.z).ravel()
    dof = sol.problem.n_corner_rows - sol.leverage[: sol.problem.n_corner_rows].sum()
    return float(np.sqrt(r_px @ r_px / max(dof, 1.0)))


def robot_noise(sol: _Solution, start: JointPrior) -> RobotNoise | None:
    """The robot's noise levels the refinement estimated, with their spread.

    The spread is the curvature's (:func:`mmv.calibration.noise_levels.level_uncertainty`,
    delta method from log sigma); where that is not determined, the spread of a variance
    estimated on ``f`` degrees of freedom (the rows' redundancy plus the prior's rows),
    ``1 / sqrt(2 f)`` relative.
    """
    pb = sol.problem
    if not pb.is_pose.any():
        return None
    rot, trans = np.degrees(pb.prior.rotation_rad), pb.prior.translation_mm
    lv = sol.levels
    if lv is not None and lv.phi_covariance is not None:
        rel = np.sqrt(np.diag(lv.phi_covariance))[1:]
    else:
        h = sol.leverage[pb.n_corner_rows:]
        offsets = np.concatenate([[0], np.cumsum(np.where(pb.is_pose, 6, 2))[:-1]])
        rows6 = offsets[pb.is_pose][:, None] + np.arange(6)[None, :]
        rel = np.array([1 / np.sqrt(2 * (float(np.sum(1.0 - h[rows6[:, k].ravel()]))
                                         + VCE_PRIOR_ROWS))
                        for k in (slice(0, 3), slice(3, 6))])
    return RobotNoise(float(rot), float(trans), float(rot * rel[0]), float(trans * rel[1]),
                      float(np.degrees(start.rotation_rad)), float(start.translation_mm))


# The user's figure of the robot's precision counts as this many rows (an inverse-gamma
# hyperprior) against the images' evidence when the noise is estimated: enough to keep a
# poorly seen level off zero, too little to hold the estimate near a figure that is off
# (users seldom know theirs; on simulated arms started 3x off, 6 rows left the rotation noise
# 1.5-2x high and X's rotation worse than Park's, 1 row within 15%).
VCE_PRIOR_ROWS = 1.0
VCE_ITERATIONS = 30
# The restricted likelihood is maximised on the problem linearised at the MAP solution; the
# MAP is re-solved at the new levels and linearised again until no level moves by more than
# LEVELS_TOLERANCE (relative), at most LEVELS_ITERATIONS times.
LEVELS_ITERATIONS = 12
LEVELS_TOLERANCE = 1e-3


def _solve(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
           X0: Array, B0: Array, T_be0: Sequence[Array] | None, sigma0_px: float,
           fixed_sigma_px: float | None, estimate_pose_noise: bool = True) -> _Solution:
    """Solve, re-estimate the noise levels from the residuals, and again until they settle.

    The corner sigma and, for end-pose stations, the robot's rotation and translation noise
    are variance components. With end-pose stations all three are the restricted maximum
    likelihood of the linearised problem (:mod:`mmv.calibration.noise_levels`, whose
    docstring says why the likelihood and not fixed-point re-estimates), re-linearised at
    each new MAP solution until they settle; their uncertainty is carried into X's. With
    joint-angle stations only, whose prior is the encoders' known quantisation, the corner
    sigma alone is re-estimated, ``sqrt(sum r^2 / (N - trace H))``, until it moves by less
    than 0.1%.
    """
    ends = list(T_be0) if T_be0 is not None else [s.T_base_end for s in stations]
    if estimate_pose_noise and any(s.end_pose is not None for s in stations):
        return _solve_levels(stations, camera, prior, X0, B0, ends, sigma0_px,
                             fixed_sigma_px)
    sigma = fixed_sigma_px if fixed_sigma_px is not None else sigma0_px
    X, B = X0, B0
    for _ in range(VCE_ITERATIONS):
        # Re-referencing at the current poses keeps the rotation vectors small and makes the
        # final Jacobian the left perturbation about the solution.
        problem = MapProblem(stations, camera, prior, X, B)
        z = _solve_fixed_sigma(problem, problem.z_from(X, B, ends), sigma)
        X, B, ends = problem.poses(z)
        if fixed_sigma_px is not None:
            break
        problem = MapProblem(stations, camera, prior, X, B)
        sol = _linearise(problem, problem.z_from(X, B, ends), sigma)
        new_sigma = max(_sigma_estimate(sol), SIGMA_FLOOR_PX)
        settled = abs(new_sigma - sigma) <= 1e-3 * sigma
        sigma = new_sigma
        if settled:
            break
    problem = MapProblem(stations, camera, prior, X, B)
    return _linearise(problem, problem.z_from(X, B, ends), sigma)


def _solve_levels(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
                  X: Array, B: Array, ends: list[Array], sigma0_px: float,
                  fixed_sigma_px: float | None) -> _Solution:
    """The MAP solve with the corner and robot noise levels at their REML estimate."""
    figures = np.array([fixed_sigma_px if fixed_sigma_px is not None else sigma0_px,
                        prior.rotation_rad, prior.translation_mm])
    free = (fixed_sigma_px is None, True, True)
    levels = figures.copy()

    def at(lv: Array) -> JointPrior:
        return replace(prior, rotation_rad=float(lv[1]), translation_mm=float(lv[2]))

    for _ in range(LEVELS_ITERATIONS):
        problem = MapProblem(stations, camera, at(levels), X, B)
        z = _solve_fixed_sigma(problem, problem.z_from(X, B, ends), levels[0])
        X, B, ends = problem.poses(z)
        problem = MapProblem(stations, camera, at(levels), X, B)
        rows = problem.linearised_rows(problem.z_from(X, B, ends), levels[0])
        new = estimate_levels(rows, levels, figures, free, SIGMA_FLOOR_PX, VCE_PRIOR_ROWS)
        settled = bool(np.all(np.abs(np.log(new / levels)) <= LEVELS_TOLERANCE))
        levels = new
        if settled:
            break
    problem = MapProblem(stations, camera, at(levels), X, B)
    z = _solve_fixed_sigma(problem, problem.z_from(X, B, ends), levels[0])
    X, B, ends = problem.poses(z)
    problem = MapProblem(stations, camera, at(levels), X, B)
    z = problem.z_from(X, B, ends)
    sol = _linearise(problem, z, levels[0])
    uncertainty = level_uncertainty(problem.linearised_rows(z, levels[0]), levels, figures,
                                    free, VCE_PRIOR_ROWS)
    return replace(sol, levels=uncertainty)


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
    out = []
    for g, members in sorted(by_group.items()):
        bad = []
        for k in sorted(members):
            if k - 1 not in members:
                continue
            a, b = members[k - 1], members[k]
            theta_A = rotation_angle(a.T_base_end[:3, :3].T @ b.T_base_end[:3, :3])
            R_B = a.T_cam_board[:3, :3] @ b.T_cam_board[:3, :3].T
            theta_B = rotation_angle(R_B)
            kB = rotvec_of(R_B)
            kB = kB / max(np.linalg.norm(kB), 1e-15)
            var_B = sum(kB @ pnp_covariance(s.T_cam_board, s.p_board_mm, camera,
                                            sigma_px)[:3, :3] @ kB for s in (a, b))
            sd = np.hypot(_motion_angle_sigma(a.T_base_end, b.T_base_end,
                                              a.end_pose is not None, prior), np.sqrt(var_B))
            if abs(theta_B - theta_A) > SCREEN_SIGMAS * sd:
                bad.append(f"motion {k - 1}->{k}: theta_B - theta_A = "
                           f"{np.degrees(theta_B - theta_A):+.4f} deg, beyond "
                           f"+- {SCREEN_SIGMAS:g} x {np.degrees(sd):.4f} deg (encoder and "
                           "camera angle noise)")
        if bad:
            out.append(Rejection(g, None, "screening", "; ".join(bad)))
    return out


def _complete_groups(stations: Sequence[CornerStation], delta_rad: float) -> list[GroupPoses]:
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
    """X (4, 4) to start from, and its method: bm if it keeps enough groups, else lm, else park.
    """
    groups = _complete_groups(stations, delta_rad)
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
                               "find too few complete ones), or try --method lm"), "park"


def board_from(stations: Sequence[CornerStation], X: Array) -> Array:
    """(4, 4) ``T_base_board``: the chordal mean of ``T_base_end_i @ X @ T_cam_board_i``."""
    Ts = [s.T_base_end @ X @ s.T_cam_board for s in stations]
    return transform(project_to_so3(sum(T[:3, :3] for T in Ts)),
                     np.mean([T[:3, 3] for T in Ts], axis=0))


def _worst_station(sol: _Solution) -> tuple[int, str, float] | None:
    """The station that stands out most, as (index, reason, severity), or None.

    Two tests: a joint angle more than ANGLE_REJECT_SIGMAS prior sigmas from its reading
    (a slip between encoder and camera), and the corner chi-square ``sum (r / sigma)^2`` on
    ``2M - leverage`` degrees of freedom with a Bonferroni-corrected p below CORNER_REJECT_P
    and an RMS above CORNER_REJECT_RATIO sigma (a blurred or misdetected board). Severity > 1
    means rejected.
    """
    # scipy.special rather than scipy.stats: the same functions without a 1-3 s import.
    from scipy.special import chdtrc, chdtri

    pb = sol.problem
    n = len(pb.stations)
    r_px = pb.corner_residuals_px(sol.z)
    rss = np.bincount(pb.sid, np.sum(r_px**2, axis=1), minlength=n)
    counts = np.bincount(pb.sid, minlength=n)
    lev = np.bincount(np.repeat(pb.sid, 2), sol.leverage[: pb.n_corner_rows], minlength=n)
    prior_r = pb.evaluate(sol.z, sol.sigma_px, jacobian=False)[0][pb.n_corner_rows:]
    worst: tuple[int, str, float] | None = None
    start = 0
    for i in range(n):
        size = 6 if pb.is_pose[i] else 2
        z_prior = prior_r[start:start + size]
        start += size
        dof = max(2 * counts[i] - lev[i], 1.0)
        stat = rss[i] / sol.sigma_px**2
        limit = chdtri(dof, CORNER_REJECT_P / n)
        rms = float(np.sqrt(rss[i] / counts[i]))
        candidates = [(min(stat / limit, rms / sol.sigma_px / CORNER_REJECT_RATIO),
                       f"corner residual RMS {rms:.3f} px is {rms / sol.sigma_px:.1f}x the "
                       f"corner noise {sol.sigma_px:.3f} px (chi-square {stat:.0f} on "
                       f"{dof:.0f} dof, p = {chdtrc(dof, stat):.1e}): a blurred or "
                       "misdetected board")]
        if pb.is_pose[i]:
            z6 = float(np.sqrt(np.sum(z_prior**2)))
            candidates.append((z6 / ANGLE_REJECT_SIGMAS / np.sqrt(2),
                               f"the end pose moved {z6:.1f} sigma from the robot's reading "
                               "to fit the image: the camera moved by other than the robot "
                               "says"))
        else:
            j = int(np.argmax(np.abs(z_prior)))
            name = ("pitch", "yaw")[j]
            d_deg = np.degrees(z_prior[j] * pb.prior.angle_rad)
            candidates.append((abs(z_prior[j]) / ANGLE_REJECT_SIGMAS,
                               f"{name} moved {d_deg:+.4f} deg from its encoder reading "
                               f"({abs(z_prior[j]):.1f} sigma of the encoder prior "
                               f"{np.degrees(pb.prior.angle_rad):.4f} deg) to fit the image: "
                               "a slip between encoder and camera"))
        severity, reason = max(candidates, key=lambda c: c[0])
        if severity > 1 and (worst is None or severity > worst[2]):
            worst = (i, reason, float(severity))
    return worst


def refine_hand_eye(stations: Sequence[CornerStation], camera: CameraModel,
                    prior: JointPrior, *, screen: bool = True, reject: bool = True,
                    corner_sigma_px: float | None = None,
                    start: HandEyeResult | None = None) -> RefineResult:
    """The joint MAP refinement of X (module docstring), with outlier screening.

    Parameters
    ----------
    stations : every station with detected corners (any group, any number per group).
    camera : intrinsics with distortion.
    prior : the joint-angle (or end-pose) prior.
    screen : reject groups whose motion angles disagree beyond the encoder and PnP noise.
    reject : after solving, drop the station that stands out most, re-solve, repeat.
    corner_sigma_px : fix the corner noise instead of estimating it from the residuals.
    start : a linear solution to start from; default bm, else lm, else park.

    Returns
    -------
    RefineResult; every left-out group and station is in ``rejections`` with its reason.
    """
    stations = list(stations)
    if len(stations) < 3:
        raise GeometryError(f"refine needs at least 3 stations with the board found, got "
                            f"{len(stations)}")
    _check_stations(stations)
    sigma0 = corner_sigma_px if corner_sigma_px is not None else \
        max(pnp_sigma_px(stations, camera), SIGMA_FLOOR_PX)
    rejections: list[Rejection] = []
    if screen:
        rejections += screen_stations(stations, camera, prior, max(sigma0, HUBER_FLOOR_PX))
        dropped = {r.group for r in rejections}
        if len(dropped) < len({s.group for s in stations}):
            stations = [s for s in stations if s.group not in dropped]
        else:
            # Rejecting everything would reject the data, not the outliers: keep all and let
            # the residual tests speak.
            rejections = []
    if start is not None:
        X0, start_method = check_hand_eye(start.X, start.method), start.method
    else:
        X0, start_method = linear_start(stations, prior.screen_delta_rad)
    B0 = board_from(stations, X0)
    sol = _solve(stations, camera, prior, X0, B0, None, sigma0, corner_sigma_px)
    max_drop = int(len(stations) * MAX_REJECTED_SHARE)
    while reject:
        worst = _worst_station(sol)
        if worst is None:
            break
        if max_drop == 0:
            raise GeometryError(_disagreement(sol, rejections, len(stations) + sum(
                r.station is not None for r in rejections)))
        i, reason, _ = worst
        st = stations[i]
        rejections.append(Rejection(st.group, st.station, "residuals", reason))
        X, B, ends = sol.problem.poses(sol.z)
        stations = stations[:i] + stations[i + 1:]
        sol = _solve(stations, camera, prior, X, B, ends[:i] + ends[i + 1:],
                     sol.sigma_px, corner_sigma_px)
        max_drop -= 1
    result = _result(sol, start_method, rejections, prior)
    check_hand_eye(result.X, "refine")
    return result


# More than this share of the stations standing out is a disagreement between the data and
# the noise model, not outliers: the refinement stops and says so instead of dropping them.
MAX_REJECTED_SHARE = 0.2


def _disagreement(sol: _Solution, rejections: list[Rejection], n_stations: int) -> str:
    """The message of a refinement that would reject more than MAX_REJECTED_SHARE."""
    pb = sol.problem
    r_px = pb.corner_residuals_px(sol.z)
    n = len(pb.stations)
    rms = np.sqrt(np.bincount(pb.sid, np.sum(r_px**2, axis=1), minlength=n) /
                  np.bincount(pb.sid, minlength=n))
    prior_r = pb.evaluate(sol.z, sol.sigma_px, jacobian=False)[0][pb.n_corner_rows:]
    sizes = np.where(pb.is_pose, 6, 2)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    moved = [float(np.sqrt(np.sum(prior_r[a:a + k] ** 2))) for a, k in zip(starts, sizes)]
    table = ", ".join(f"g{s.group}s{s.station} {rms[i]:.2f} px/{moved[i]:.1f} sigma"
                      for i, s in enumerate(pb.stations))
    dropped = "; ".join(f"group {r.group} station {r.station}: {r.reason}"
                        for r in rejections if r.station is not None)
    return (f"refine: more than {MAX_REJECTED_SHARE:.0%} of the {n_stations} stations stand out "
            f"against the noise model (corner noise {sol.sigma_px:.3f} px), so the data and the "
            "model disagree and none is dropped"
            + (f" (already: {dropped})" if dropped else "") +
            f". Per station, corner residual RMS / how far the end pose moved from its "
            f"reading: {table}. " + (
                "Check the robot's pose readings (and platform.rotation_precision_deg, "
                "translation_precision_mm, the starting figures), or try --method park"
                if pb.is_pose.any() else
                "Check the encoders for slips and platform.encoder_resolution_deg, or try "
                "--method bm"))


def _check_stations(stations: Sequence[CornerStation]) -> None:
    """GeometryError naming the first station whose poses or corners are unusable."""
    def named():
        for s in stations:
            yield f"group {s.group} station {s.station} T_base_end", s.T_base_end
            yield f"group {s.group} station {s.station} T_cam_board", s.T_cam_board

    check_input_poses(named(), "refine")
    for s in stations:
        if not np.all(np.isfinite(s.q_px)):
            raise GeometryError(f"refine: group {s.group} station {s.station}: the corners "
                                "q_px are not finite (NaN or inf): check that station's "
                                "detection")
    check_motions_turn([s.T_base_end for s in stations], "refine")


def _result(sol: _Solution, start_method: str, rejections: list[Rejection],
            start: JointPrior) -> RefineResult:
    pb = sol.problem
    X, B, ends = pb.poses(sol.z)
    r_px = pb.corner_residuals_px(sol.z)
    n = len(pb.stations)
    rms = np.sqrt(np.bincount(pb.sid, np.sum(r_px**2, axis=1), minlength=n) /
                  np.bincount(pb.sid, minlength=n))
    fits = tuple(
        StationFit(s.group, s.station, float(rms[i]),
                   None if pb.is_pose[i] else sol.z[pb.col0[i]:pb.col0[i] + 2].copy(), ends[i])
        for i, s in enumerate(pb.stations))
    # The noise levels are estimates too: their uncertainty moves X along G = dX/dphi.
    model = sol.covariance[:6, :6].copy()
    if sol.levels is not None:
        model = model + sol.levels.x_covariance()
    inflation = covariance_inflation(model, station_jackknife(sol), n)
    cov = model * inflation
    sd = np.sqrt(np.diag(cov))
    return RefineResult(X, B, cov, np.degrees(sd[:3]), sd[3:], sol.sigma_px, fits,
                        start_method, tuple(rejections), sol.cost, robot_noise(sol, start),
                        model, inflation)


def station_jackknife(sol: _Solution) -> Array | None:
    """(6, 6) covariance of X from its leave-one-station-out solutions, linearised.

    Without station i (its corner and prior rows, and its own pose unknowns) one Gauss-Newton
    step from the solution moves the rest by ``N_i^-1 (J_i^T r_i - g)``, ``N_i = J^T J -
    J_i^T J_i`` over the remaining columns (``g = J^T r``, zero at the solution): exact for a
    linear problem, and cheap. The jackknife
    ``(n - 1) / n * sum (d_i - mean)^2`` of X's part ``d_i`` holds whatever the noise within
    a view is (corner errors alike in one image, a board not flat): only the stations need
    be independent. Where the noise levels were estimated (end-pose stations), each fold
    estimates them again without its station (:func:`mmv.calibration.noise_levels.fold_steps`),
    as the actual leave-one-out solve does: on few stations they move with the data, and X
    with them. None below 4 stations or when a solve without one is not determined.
    """
    pb = sol.problem
    n = len(pb.stations)
    if n < 4:
        return None
    lv = sol.levels
    if lv is not None and lv.figures is not None:
        try:
            d = fold_steps(pb.linearised_rows(sol.z, sol.sigma_px), lv.sigmas, lv.figures,
                           lv.free, SIGMA_FLOOR_PX, VCE_PRIOR_ROWS)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(d)):
            return None
        dev = d - d.mean(axis=0)
        return (n - 1) / n * dev.T @ dev
    r = pb.evaluate(sol.z, sol.sigma_px, jacobian=False)[0]
    # The solution is stationary for the Huber cost, not for plain least squares: with the
    # Huber weights at the solution (its iteratively reweighted form) the gradient vanishes.
    w = np.sqrt(np.minimum(1.0, huber_thresholds(pb, sol.sigma_px) /
                           np.maximum(np.abs(r), 1e-300)))
    r, J = r * w, sol.J * w[:, None]
    N = J.T @ J
    g = J.T @ r
    sizes = np.where(pb.is_pose, 6, 2)
    prior0 = pb.n_corner_rows + np.concatenate([[0], np.cumsum(sizes)[:-1]])
    corner_rows = np.repeat(pb.sid, 2)
    d = []
    for i in range(n):
        rows = np.concatenate([np.flatnonzero(corner_rows == i),
                               np.arange(prior0[i], prior0[i] + sizes[i])])
        keep = np.ones(pb.n_params, bool)
        keep[pb.col0[i]:pb.col0[i] + sizes[i]] = False
        Ji = J[np.ix_(rows, keep)]
        Ni = N[np.ix_(keep, keep)] - Ji.T @ Ji
        try:
            step = np.linalg.solve(Ni, Ji.T @ r[rows] - g[keep])
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        d.append(step[:6])  # X's unknowns come first, before any station's
    d = np.array(d)
    dev = d - d.mean(axis=0)
    return (n - 1) / n * dev.T @ dev


# The stations' scatter widens the model covariance when the jackknife's mean variance ratio
# exceeds 1 by more than this many of its own standard errors (sqrt(2 / (n - 1)) for n
# stations): the noise model then leaves something out, and the stations, not the model, set
# X's uncertainty. Below, the model stands (its own estimate is the less noisy one).
INFLATION_SIGNIFICANCE = 2.0


def covariance_inflation(model: Array, jackknife: Array | None, n_stations: int) -> float:
    """The factor the model covariance of X is widened by: the mean over the six axes of the
    jackknife's variance over the model's, where that is significantly above 1; else 1."""
    if jackknife is None or n_stations < 4:
        return 1.0
    ratio = float(np.mean(np.diag(jackknife) / np.diag(model)))
    threshold = 1.0 + INFLATION_SIGNIFICANCE * np.sqrt(2.0 / (n_stations - 1))
    return ratio if np.isfinite(ratio) and ratio > threshold else 1.0


def predict_corners_px(station: CornerStation, X: Array, T_base_board: Array,
                       camera: CameraModel) -> Array:
    """(M, 2) corners of a station predicted from its readings alone, pixels."""
    from mmv.calibration.camera import project_from

    T_cam_board = invert(X) @ invert(station.T_base_end) @ T_base_board
    return project_from(T_cam_board, station.p_board_mm, camera)
