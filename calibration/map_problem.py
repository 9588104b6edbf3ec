"""The MAP problem of the joint refinement: residuals, their analytic Jacobian, the priors'
whitening and the robust loss (the problem itself: :mod:`mmv.calibration.refine`).

Pose-correlated error. A robot's pose error is not all drawn anew at each station: its
kinematic errors (a joint's offset, a link's length) move nearby poses alike. Where the
prior asks for it (``JointPrior.field``), an ``end_pose`` reading's error is modelled as
independent noise plus the first-order term of a smooth error field over the workspace,

    rho_i = R_read_i F_r u_i,    kappa_i = F_t u_i,    u_i = (p_i - c) / r,

``p_i`` the flange's position in the reading, ``c`` their mean and ``r`` their RMS distance
from it, ``F_r`` (rad, the rotation error in the end frame) and ``F_t`` (mm, in base) 3x3
unknowns shared by every station, with Gaussian priors of ``field_rotation_rad`` and
``field_translation_mm`` per entry. The field's constant term needs no unknown: a constant
rotation error in the end frame moves X, a constant translation error in base moves the
board, and both are estimated anyway. Why it matters: an error alike over nearby stations
does not average out as independent noise does, and the translations, which constrain X's
rotation through the board's distance (a 0.3 mm error over 450 mm is 0.04 deg), then pull
the rotation off; the field takes up that part. Its levels are estimated with the others
(:mod:`mmv.calibration.noise_levels`), so data without such an error leave it small. With
every view at about one distance from the board, ``u_i`` is about a multiple of the optical
axis, and the isotropic part of ``F_t`` moves the camera as X's depth does: the prior tells
them apart, and X's sigma along the axis widens (docs/method.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel, project_with_jacobian
from mmv.calibration.geometry import (
    cross,
    homogeneous,
    invert,
    left_jacobian,
    matmul3,
    matrix_from_rotvec,
    pitch_yaw_of,
    rotations_from_angles,
    rotvec_of,
    skew,
)
from mmv.calibration.noise_levels import LinearisedRows
from mmv.calibration.robust_lsq import huber_weights
from mmv.calibration.stations import CornerStation, JointPrior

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
# The error field's unknowns: F_r and F_t, row by row (module docstring).
FIELD_SIZE = 18
# Where X's and the board's 12 unknowns end and the field's begin.
SHARED_POSES = 12
# The Huber threshold of the field's prior rows: none reaches it (its square stays finite).
FIELD_THRESHOLD = 1e100


def shared_pose_columns(Jc: Array, D: Array, R_X: Array, R_be: Array, v: Array, Rp: Array,
                        z: Array) -> tuple[Array, Array]:
    """Fill the corners' Jacobian ``Jc`` (P, 2, params) by X's and the board pose's left
    perturbations (columns 0-12, as ``z[0:12]``), for ``p_cam = R_X^T (R_be^T (R_B p + t_B
    - t_be) - t_X)`` with ``D = dq/dp_cam`` (P, 2, 3), ``v = p_end - t_X`` and ``Rp = R_B
    p``; and return ``G = dq/dp_end`` and ``H = dq/dp_base`` (P, 2, 3), which a station's
    own unknowns chain on. Shared by the refinement and the chain fit
    (:mod:`mmv.calibration.kinematics`)."""
    P = len(v)
    G = (D.reshape(-1, 3) @ R_X.T).reshape(P, 2, 3)  # d q / d p_end
    H = matmul3(G, R_be.transpose(0, 2, 1))  # d q / d p_base
    # g^T [a]x = (g x a)^T, row by row.
    Jc[:, :, 0:3] = (cross(G, v[:, None, :]).reshape(-1, 3)
                     @ left_jacobian(z[0:3])).reshape(P, 2, 3)
    Jc[:, :, 3:6] = -G
    Jc[:, :, 6:9] = -(cross(H, Rp[:, None, :]).reshape(-1, 3)
                      @ left_jacobian(z[6:9])).reshape(P, 2, 3)
    Jc[:, :, 9:12] = H
    return G, H


class MapProblem:
    """The MAP residuals and their analytic Jacobian for a fixed set of stations.

    The unknown vector ``z`` is ``[omega_X, t_X - t_X_ref, phi_B, t_B - t_B_ref, f, s_0, s_1,
    ...]`` with ``R_X = Exp(omega_X) @ R_X_ref``, ``R_B = Exp(phi_B) @ R_B_ref`` (left
    perturbations), ``f`` the error field's 18 unknowns where the prior has one (module
    docstring; else none), and per station either ``s_i = (pitch, yaw)`` (rad, absolute) or
    ``s_i = (rho, kappa)``, ``T_base_end = [Exp(rho) @ R_meas, t_meas + kappa]``. The rows:
    every corner's, each station's prior rows ``W_i (s_i - reading_i - H_i f)``, and the
    field's prior rows ``f / tau``.

    Each station's corners depend only on the 12 shared unknowns and on its own ``s_i``, its
    prior rows on its ``s_i`` and ``f``: the Jacobian is block-sparse (dense columns for the
    shared unknowns plus one small block per station).
    """

    def __init__(self, stations: Sequence[CornerStation], camera: CameraModel,
                 prior: JointPrior, X_ref: Array, T_base_board_ref: Array):
        self.stations = list(stations)
        self.camera = camera
        self.prior = prior
        self.X_ref = X_ref
        self.T_base_board_ref = T_base_board_ref
        S = len(self.stations)
        self.is_pose = np.array([s.end_pose is not None for s in self.stations], bool)
        sizes = np.where(self.is_pose, 6, 2)
        self.n_field = FIELD_SIZE if prior.field and self.is_pose.any() else 0
        self.n_shared = SHARED_POSES + self.n_field
        self.col0 = self.n_shared + np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.n_params = self.n_shared + int(sizes.sum())
        counts = np.array([len(s.q_px) for s in self.stations])
        self.sid = np.repeat(np.arange(S), counts)
        self.p_board = np.concatenate([s.p_board_mm for s in self.stations])
        self.q_obs = np.concatenate([s.q_px for s in self.stations])
        self.n_corner_rows = 2 * len(self.sid)
        self.n_prior_rows = int(sizes.sum())
        self.n_rows = self.n_corner_rows + self.n_prior_rows + self.n_field
        # Each station's map of the field's unknowns onto its own (zero without a field).
        self.field_maps = field_design(self.stations, self.n_field)
        self.field_sigma = np.array([prior.field_rotation_rad] * 9 +
                                    [prior.field_translation_mm] * 9)[: self.n_field]
        self.prior_sigma = np.concatenate([
            [prior.rotation_rad] * 3 + [prior.translation_mm] * 3 if p else
            [prior.angle_rad] * 2 for p in self.is_pose])
        # Whitening of each station's prior rows: diag(1 / sigma), or for an inverted
        # reading the inverse Cholesky factor of the noise carried through the inversion.
        self.prior_whitening = _block_diag([
            pose_prior_whitening(s.end_pose, prior) if s.inverted_reading else
            np.diag(1.0 / np.array([prior.rotation_rad] * 3 + [prior.translation_mm] * 3
                                   if p else [prior.angle_rad] * 2))
            for s, p in zip(self.stations, self.is_pose)])
        self.readings = [np.zeros(6) if p else s.encoder_rad
                         for s, p in zip(self.stations, self.is_pose)]
        # Index arrays of evaluate's, fixed by the stations: each station's own unknowns and
        # readings in prior-row order, and where each corner's derivatives by its station's
        # unknowns go in the flattened Jacobian, (P_kind, 2, k).
        self._own_cols = np.concatenate([np.arange(c, c + k) for c, k in zip(self.col0, sizes)])
        self._readings = np.concatenate(self.readings)
        self._R_read = np.array([s.end_pose[:3, :3] for s in self.stations
                                 if s.end_pose is not None]).reshape(-1, 3, 3)
        self._t_read = np.array([s.end_pose[:3, 3] for s in self.stations
                                 if s.end_pose is not None]).reshape(-1, 3)
        pose_pt = self.is_pose[self.sid]
        self._angle_pts, self._pose_pts = np.flatnonzero(~pose_pt), np.flatnonzero(pose_pt)
        self._angle_idx, self._pose_idx = (
            ((2 * pts[:, None, None] + np.arange(2)[None, :, None]) * self.n_params
             + self.col0[self.sid[pts]][:, None, None] + np.arange(k)[None, None, :])
            for pts, k in ((self._angle_pts, 2), (self._pose_pts, 6)))

    def z_from(self, X: Array, B: Array, T_base_end: Sequence[Array],
               field: Array | None = None) -> Array:
        """The unknown vector of given poses: X, ``T_base_board``, each station's end pose
        and the error field's unknowns (zero when not given)."""
        z = np.zeros(self.n_params)
        z[0:3] = rotvec_of(X[:3, :3] @ self.X_ref[:3, :3].T)
        z[3:6] = X[:3, 3] - self.X_ref[:3, 3]
        z[6:9] = rotvec_of(B[:3, :3] @ self.T_base_board_ref[:3, :3].T)
        z[9:12] = B[:3, 3] - self.T_base_board_ref[:3, 3]
        if field is not None and self.n_field:
            z[SHARED_POSES:self.n_shared] = field
        for i, (st, T) in enumerate(zip(self.stations, T_base_end)):
            c = self.col0[i]
            if self.is_pose[i]:
                z[c:c + 3] = rotvec_of(T[:3, :3] @ st.end_pose[:3, :3].T)
                z[c + 3:c + 6] = T[:3, 3] - st.end_pose[:3, 3]
            else:
                z[c:c + 2] = pitch_yaw_of(T[:3, :3])
        return z

    def field_of(self, z: Array) -> Array | None:
        """The error field's unknowns in ``z`` (F_r's rows then F_t's), or None without one."""
        return z[SHARED_POSES:self.n_shared].copy() if self.n_field else None

    def z_start(self, X: Array, B: Array) -> Array:
        """The unknown vector at X, B and every station at its reading."""
        return self.z_from(X, B, [s.T_base_end for s in self.stations])

    def poses(self, z: Array) -> tuple[Array, Array, list[Array]]:
        """X (4, 4), ``T_base_board`` (4, 4) and each station's ``T_base_end`` at ``z``."""
        R_X, t_X, R_B, t_B = self._shared_poses(z)
        R_be, t_be = self.end_poses(z)
        return (homogeneous(R_X, t_X), homogeneous(R_B, t_B),
                [homogeneous(R, t) for R, t in zip(R_be, t_be)])

    def _shared_poses(self, z: Array) -> tuple[Array, Array, Array, Array]:
        """``R_X``, ``t_X``, ``R_B``, ``t_B`` at ``z`` (left perturbations of the references)."""
        R = matrix_from_rotvec(np.stack([z[0:3], z[6:9]]))
        return (R[0] @ self.X_ref[:3, :3], self.X_ref[:3, 3] + z[3:6],
                R[1] @ self.T_base_board_ref[:3, :3], self.T_base_board_ref[:3, 3] + z[9:12])

    def end_poses(self, z: Array) -> tuple[Array, Array]:
        """Every station's ``R_base_end`` (S, 3, 3) and ``t_base_end`` (S, 3) mm at ``z``."""
        R = np.empty((len(self.stations), 3, 3))
        t = np.zeros((len(self.stations), 3))
        angles = ~self.is_pose
        if angles.any():
            c = self.col0[angles]
            R[angles] = rotations_from_angles(z[c], z[c + 1])
        if self.is_pose.any():
            c = self.col0[self.is_pose][:, None] + np.arange(3)
            R[self.is_pose] = matrix_from_rotvec(z[c]) @ self._R_read
            t[self.is_pose] = self._t_read + z[c + 3]
        return R, t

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
        R_X, t_X, R_B, t_B = self._shared_poses(z)
        R_st, t_st = self.end_poses(z)
        R_be, t_be = R_st[self.sid], t_st[self.sid]
        Rp = self.p_board @ R_B.T
        w = Rp + t_B - t_be
        p_end = matmul3(w[:, None, :], R_be)[:, 0]  # R_be^T w
        v = p_end - t_X
        q, D = project_with_jacobian(v @ R_X, self.camera)
        r = np.empty(self.n_rows)
        r[: self.n_corner_rows] = ((q - self.q_obs) / sigma_px).ravel()
        f = z[SHARED_POSES:self.n_shared]
        prior_end = self.n_corner_rows + self.n_prior_rows
        r[self.n_corner_rows:prior_end] = self.prior_whitening @ (
            z[self._own_cols] - self._readings - self.field_maps @ f)
        r[prior_end:] = f / self.field_sigma
        if not jacobian:
            return r, None

        J = np.zeros((self.n_rows, self.n_params))
        Jc = J[: self.n_corner_rows].reshape(-1, 2, self.n_params)
        G, H = shared_pose_columns(Jc, D, R_X, R_be, v, Rp, z)
        flat = J.reshape(-1)
        a = self._angle_pts
        if a.size:
            # R_be = Rot_y(yaw) Rot_x(pitch) holds each angle's cosine and sine as entries.
            Ra, wa, pe, Ga = R_be[a], w[a], p_end[a], G[a]
            cos_p, sin_p, cos_y, sin_y = Ra[:, 1, 1], -Ra[:, 1, 2], Ra[:, 0, 0], -Ra[:, 2, 0]
            u0 = cos_y * wa[:, 0] - sin_y * wa[:, 2]  # (Ry^T w)_x
            u2 = sin_y * wa[:, 0] + cos_y * wa[:, 2]  # (Ry^T w)_z
            # -e_x x p_end = (0, p_z, -p_y); -Rx^T (e_y x Ry^T w) = (-u_z, sin_p u_x, cos_p u_x).
            d_pitch = Ga[:, :, 1] * pe[:, None, 2] - Ga[:, :, 2] * pe[:, None, 1]
            d_yaw = (-Ga[:, :, 0] * u2[:, None] + Ga[:, :, 1] * (sin_p * u0)[:, None]
                     + Ga[:, :, 2] * (cos_p * u0)[:, None])
            flat[self._angle_idx] = np.stack([d_pitch, d_yaw], -1)
        m = self._pose_pts
        if m.size:
            # G R_be^T [w]x J_l = H [w]x J_l, per point with its station's J_l.
            rho = z[self.col0[self.is_pose][:, None] + np.arange(3)]
            Jl = np.zeros((len(self.stations), 3, 3))
            Jl[self.is_pose] = left_jacobian(rho)
            Hm = H[m]
            flat[self._pose_idx] = np.concatenate(
                [matmul3(cross(Hm, w[m][:, None, :]), Jl[self.sid[m]]), -Hm], axis=2)
        J[: self.n_corner_rows] /= sigma_px
        prior_rows = np.arange(self.n_corner_rows, prior_end)
        J[np.ix_(prior_rows, self._own_cols)] = self.prior_whitening
        if self.n_field:
            J[self.n_corner_rows:prior_end, SHARED_POSES:self.n_shared] = \
                -self.prior_whitening @ self.field_maps
            J[prior_end:, SHARED_POSES:self.n_shared] = np.diag(1.0 / self.field_sigma)
        return r, J

    def linearised_rows(self, z: Array, sigma_px: float) -> LinearisedRows:
        """The problem linearised at ``z`` in raw units, by kind of row, with the robust
        weights at the levels it was solved at (for :mod:`mmv.calibration.noise_levels`)."""
        r, J = self.evaluate(z, sigma_px)
        assert J is not None  # asked for
        w = huber_weights(r, huber_thresholds(self, sigma_px))
        nc = self.n_corner_rows
        sizes = np.where(self.is_pose, 6, 2)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        f = z[SHARED_POSES:self.n_shared]
        cols, errs, weights, coupling = [], [], [], []
        maps: list[Array | None] = []
        fixed: list[Array | None] = []
        for i, st in enumerate(self.stations):
            c, k = self.col0[i], sizes[i]
            H = self.field_maps[starts[i]:starts[i] + k]
            cols.append(np.arange(c, c + k))
            errs.append(z[c:c + k] - self.readings[i] - H @ f)
            weights.append(w[nc + starts[i]:nc + starts[i] + k])
            coupling.append(H)
            if self.is_pose[i]:
                maps.append(reading_noise_map(st.end_pose) if st.inverted_reading
                            else np.eye(6))
                fixed.append(None)
            else:
                maps.append(None)
                fixed.append(np.full(2, self.prior.angle_rad))
        return LinearisedRows.from_jacobian(
            r[:nc] * sigma_px, J[:nc] * sigma_px, w[:nc], np.repeat(self.sid, 2), cols, errs,
            weights, maps, fixed, coupling, f.copy(), SHARED_POSES)

    def sparsity(self) -> Array:
        """(n_rows, n_params) bool: which unknowns each residual depends on."""
        A = np.zeros((self.n_rows, self.n_params), bool)
        Ac = A[: self.n_corner_rows].reshape(-1, 2, self.n_params)
        Ac[:, :, :12] = True
        for i, (c, p) in enumerate(zip(self.col0, self.is_pose)):
            Ac[self.sid == i, :, c:c + (6 if p else 2)] = True
        # A station's prior rows meet all its own unknowns (an inverted reading's whitening
        # is a full block) and, with an error field, the field's unknowns.
        row = self.n_corner_rows
        for c, p in zip(self.col0, self.is_pose):
            k = 6 if p else 2
            A[row:row + k, c:c + k] = True
            if self.n_field and p:
                A[row:row + k, SHARED_POSES:self.n_shared] = True
            row += k
        field_cols = np.arange(SHARED_POSES, self.n_shared)
        A[np.arange(row, self.n_rows), field_cols] = True
        return A


def _block_diag(blocks: Sequence[Array]) -> Array:
    """The block-diagonal matrix of ``blocks`` (scipy.linalg's block_diag; numpy alone,
    without scipy.linalg's import)."""
    rows = sum(b.shape[0] for b in blocks)
    cols = sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def field_design(stations: Sequence[CornerStation], n_field: int) -> Array:
    """(sum k_i, n_field) the map ``H`` of the error field's unknowns onto every station's
    own unknowns, stacked in station order (module docstring): for a robot station
    ``[R_read kron(I, u^T), 0; 0, kron(I, u^T)]``, carried through the inversion of an
    eye-to-hand reading (:func:`reading_noise_map`); zero rows for joint-angle stations."""
    sizes = [6 if s.end_pose is not None else 2 for s in stations]
    H = np.zeros((sum(sizes), n_field))
    if not n_field:
        return H
    reads = {i: invert(s.end_pose) if s.inverted_reading else s.end_pose
             for i, s in enumerate(stations) if s.end_pose is not None}
    positions = np.array([T[:3, 3] for T in reads.values()])
    centre = positions.mean(axis=0)
    radius = max(float(np.sqrt(np.mean(np.sum((positions - centre) ** 2, axis=1)))), 1.0)
    start = 0
    for i, k in enumerate(sizes):
        if i in reads:
            T = reads[i]
            u = (T[:3, 3] - centre) / radius
            K = np.kron(np.eye(3), u[None, :])  # F @ u = K @ (F's rows)
            Hi = np.zeros((6, n_field))
            Hi[:3, :9] = T[:3, :3] @ K
            Hi[3:, 9:] = K
            st = stations[i]
            assert st.end_pose is not None  # in reads
            H[start:start + 6] = reading_noise_map(st.end_pose) @ Hi if st.inverted_reading \
                else Hi
        start += k
    return H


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


def huber_loss(thresholds: Array):
    """The ``loss`` callable of scipy: Huber with a threshold per (whitened) residual.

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
    """(n_rows,) Huber threshold of each whitened residual: 3 sigma in its own units. The
    error field's prior rows stay quadratic (a threshold no residual reaches): they are a
    prior on shared unknowns, not measurements that can be outliers, and the levels'
    likelihood takes them as Gaussian."""
    return np.concatenate([
        np.full(problem.n_corner_rows, HUBER_SIGMAS * max(sigma_px, HUBER_FLOOR_PX) / sigma_px),
        np.full(problem.n_prior_rows, HUBER_SIGMAS),
        np.full(problem.n_field, FIELD_THRESHOLD)])


def map_cost(problem: MapProblem, z: Array, sigma_px: float, r: Array | None = None) -> float:
    """The robust MAP cost the refinement minimises: ``0.5 * sum rho(r_i^2)`` (scipy's);
    ``r`` the whitened residuals at ``z`` where they are at hand."""
    if r is None:
        r, _ = problem.evaluate(z, sigma_px, jacobian=False)
    return 0.5 * float(np.sum(huber_loss(huber_thresholds(problem, sigma_px))(r**2)[0]))


