"""The MAP problem of the joint refinement: residuals, their analytic Jacobian, the priors'
whitening and the robust loss (the problem itself: :mod:`mmv.calibration.refine`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import block_diag

from mmv.calibration.camera import CameraModel, project_with_jacobian
from mmv.calibration.geometry import (
    T_base_end_from_angles,
    homogeneous,
    invert,
    left_jacobian,
    matrix_from_rotvec,
    pitch_yaw_of,
    rot_x,
    rot_y,
    rotvec_of,
    skew,
)
from mmv.calibration.noise_levels import LinearisedRows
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
                 prior: JointPrior, X_ref: Array, T_base_board_ref: Array):
        self.stations = list(stations)
        self.camera = camera
        self.prior = prior
        self.X_ref = X_ref
        self.T_base_board_ref = T_base_board_ref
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
        z[6:9] = rotvec_of(B[:3, :3] @ self.T_base_board_ref[:3, :3].T)
        z[9:12] = B[:3, 3] - self.T_base_board_ref[:3, 3]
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
        X = homogeneous(matrix_from_rotvec(z[0:3]) @ self.X_ref[:3, :3],
                        self.X_ref[:3, 3] + z[3:6])
        B = homogeneous(matrix_from_rotvec(z[6:9]) @ self.T_base_board_ref[:3, :3],
                        self.T_base_board_ref[:3, 3] + z[9:12])
        ends = []
        for i, st in enumerate(self.stations):
            c = self.col0[i]
            if self.is_pose[i]:
                ends.append(homogeneous(matrix_from_rotvec(z[c:c + 3]) @ st.end_pose[:3, :3],
                                        st.end_pose[:3, 3] + z[c + 3:c + 6]))
            else:
                ends.append(T_base_end_from_angles(z[c], z[c + 1]))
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
        assert J is not None  # asked for
        w = np.minimum(1.0, huber_thresholds(self, sigma_px) / np.maximum(np.abs(r), 1e-300))
        nc = self.n_corner_rows
        sizes = np.where(self.is_pose, 6, 2)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        cols, errs, weights = [], [], []
        maps: list[Array | None] = []
        fixed: list[Array | None] = []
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
    """(n_rows,) Huber threshold of each whitened residual: 3 sigma in its own units."""
    return np.concatenate([
        np.full(problem.n_corner_rows, HUBER_SIGMAS * max(sigma_px, HUBER_FLOOR_PX) / sigma_px),
        np.full(problem.n_rows - problem.n_corner_rows, HUBER_SIGMAS)])


def map_cost(problem: MapProblem, z: Array, sigma_px: float) -> float:
    """The robust MAP cost the refinement minimises: ``0.5 * sum rho(r_i^2)`` (scipy's)."""
    r, _ = problem.evaluate(z, sigma_px, jacobian=False)
    return 0.5 * float(np.sum(huber_loss(huber_thresholds(problem, sigma_px))(r**2)[0]))


