"""Multi-view triangulation of corners seen by one moving camera (motion stereo).

docs/method.md, "Measuring with the calibration" (paper sec. 4): each corner is triangulated
from all the views that see it, with a linear start from undistorted rays and a refinement of
the reprojection error in every view through the lens distortion. Frames, units and the pixel
convention: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.camera import CameraModel, project_with_jacobian
from mmv.calibration.geometry import invert
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TriangulationResult:
    """Corners triangulated from several views.

    Attributes
    ----------
    points_base_mm : (N, 3) float, mm, ``base``
        The refined points, in the order of the input rows.
    reprojection_rms_px : (N,) float, px
        ``sqrt(mean_j |q_ij - project_j(P_i)|^2)`` over the views j that see corner i.
    max_ray_angle_deg : (N,) float, degrees
        Largest angle between two observed (undistorted) rays of corner i: its parallax.
        Small angles mean a weak depth.
    n_views : (N,) int
        How many views see corner i.
    """

    points_base_mm: Array
    reprojection_rms_px: Array
    max_ray_angle_deg: Array
    n_views: NDArray[np.int64]


def _checked_camera(camera: CameraModel) -> CameraModel:
    """``camera`` when its matrix and distortion are finite numbers; else an InputError."""
    if not (np.all(np.isfinite(camera.K)) and np.all(np.isfinite(camera.dist))):
        raise InputError("the camera's K and dist must be finite numbers")
    return camera


def _as_pose(T: ArrayLike, name: str) -> Array:
    """Validated (4, 4) rigid transform."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{name} must be a finite (4, 4) transform, got shape {T.shape}")
    return T


def _project_cam_jacobians(p_base_mm: Array, T_cam_base: Array,
                           camera: CameraModel) -> tuple[Array, Array, Array]:
    """Pixels (N, 2), their Jacobian (N, 2, 3) w.r.t. the camera-frame point, px/mm, and
    w.r.t. the base point (N, 2, 3), px/mm (the chain rule through ``p_cam = R p_base + t``
    needs only ``R_cam_base``)."""
    R_cam_base = T_cam_base[:3, :3]
    q, dq_dpcam = project_with_jacobian(p_base_mm @ R_cam_base.T + T_cam_base[:3, 3], camera)
    return q, dq_dpcam, dq_dpcam @ R_cam_base


def _project_cam(p_base_mm: Array, T_cam_base: Array,
                 camera: CameraModel) -> tuple[Array, Array]:
    """Pixels (N, 2) and their Jacobian (N, 2, 3) in px/mm w.r.t. the base point."""
    q, _, J = _project_cam_jacobians(p_base_mm, T_cam_base, camera)
    return q, J


def project(p_base_mm: ArrayLike, T_base_cam: ArrayLike, camera: CameraModel) -> Array:
    """Project base-frame points into one camera with its lens distortion.

    Parameters
    ----------
    p_base_mm : (N, 3) float, mm, ``base``
    T_base_cam : (4, 4) float
        The camera's pose: maps ``cam`` into ``base``.
    camera : the intrinsics with lens distortion.

    Returns
    -------
    (N, 2) float, px
        Pixel coordinates (``cv2.projectPoints`` model, pixel (0, 0) the centre of the top-left
        pixel).
    """
    p = np.asarray(p_base_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"p_base_mm must be (N, 3), got shape {p.shape}")
    camera = _checked_camera(camera)
    T_cam_base = invert(_as_pose(T_base_cam, "T_base_cam"))
    if p.shape[0] == 0:
        return np.empty((0, 2))
    return _project_cam(p, T_cam_base, camera)[0]


def _validate_views(
    q_px: Sequence[ArrayLike], T_base_cam: Sequence[ArrayLike]
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Stacked pixels (V, N, 2), poses (V, 4, 4) and the seen mask (V, N)."""
    if len(q_px) != len(T_base_cam):
        raise InputError(f"q_px has {len(q_px)} views but T_base_cam has {len(T_base_cam)} poses")
    if len(q_px) < 2:
        raise GeometryError(
            f"triangulation needs at least two views, got {len(q_px)}: take another station"
        )
    qs = [np.asarray(q, dtype=float) for q in q_px]
    for j, q in enumerate(qs):
        if q.ndim != 2 or q.shape[1] != 2:
            raise InputError(f"q_px[{j}] must be (N, 2) pixels, got shape {q.shape}")
        if q.shape[0] != qs[0].shape[0]:
            raise InputError(f"q_px[{j}] has {q.shape[0]} corners but q_px[0] has {qs[0].shape[0]}")
    q = np.stack(qs)
    nan = np.isnan(q)
    if np.any(nan[..., 0] != nan[..., 1]):
        j, i = np.argwhere(nan[..., 0] != nan[..., 1])[0]
        raise InputError(f"q_px[{j}][{i}] has one NaN coordinate: mark a missing corner by two")
    if np.any(np.isinf(q)):
        raise InputError("q_px holds infinite pixel coordinates")
    T = np.stack([_as_pose(T, f"T_base_cam[{j}]") for j, T in enumerate(T_base_cam)])
    return q, T, ~nan[..., 0]


def _rays_base(q: Array, seen: NDArray[np.bool_], T: Array, camera: CameraModel) -> Array:
    """Unit ray directions (V, N, 3) in ``base`` of the observed pixels; NaN where unseen."""
    V, N, _ = q.shape
    d = np.full((V, N, 3), np.nan)
    for j in range(V):
        if not seen[j].any():
            continue
        xy = cv2.undistortPoints(q[j, seen[j]].reshape(-1, 1, 2), camera.K,
                                 camera.dist).reshape(-1, 2)
        d_cam = np.column_stack([xy, np.ones(len(xy))])
        d_base = d_cam @ T[j, :3, :3].T
        d[j, seen[j]] = d_base / np.linalg.norm(d_base, axis=1, keepdims=True)
    return d


def _max_ray_angle_rad(d: Array) -> Array:
    """Largest pairwise angle (N,) between the rays (V, N, 3) of each point; NaN rays skipped.

    ``atan2(|a x b|, a . b)`` keeps its accuracy for the nearly parallel rays that matter here.
    """
    V = d.shape[0]
    best = np.zeros(d.shape[1])
    for a in range(V):
        for b in range(a + 1, V):
            ang = np.arctan2(
                np.linalg.norm(np.cross(d[a], d[b]), axis=1), np.sum(d[a] * d[b], axis=1)
            )
            best = np.fmax(best, ang)
    return best


def _midpoint(d: Array, seen: NDArray[np.bool_], centres_mm: Array) -> Array:
    """(N, 3) point closest in least squares to all its rays (the linear start).

    Minimises ``sum_j |(I - d_j d_j^T)(P - c_j)|^2``: a (3, 3) system per point.
    """
    w = seen[..., None, None].astype(float)
    d0 = np.where(seen[..., None], d, 0.0)
    proj = w * (np.eye(3) - d0[..., :, None] * d0[..., None, :])  # (V, N, 3, 3)
    A = proj.sum(axis=0)
    b = np.einsum("vnij,vj->ni", proj, centres_mm)
    return np.linalg.solve(A, b[..., None])[..., 0]


def _residuals(
    p: Array, q: Array, seen: NDArray[np.bool_], T_cam_base: Array, camera: CameraModel
) -> tuple[Array, Array]:
    """Residuals (N, V, 2) px and Jacobians (N, V, 2, 3) px/mm, zero where a view is unseen."""
    V, N, _ = q.shape
    r = np.zeros((N, V, 2))
    J = np.zeros((N, V, 2, 3))
    for j in range(V):
        qj, Jj = _project_cam(p, T_cam_base[j], camera)
        r[:, j] = np.where(seen[j, :, None], qj - np.nan_to_num(q[j]), 0.0)
        J[:, j] = np.where(seen[j, :, None, None], Jj, 0.0)
    return r, J


def _refine(
    p: Array,
    q: Array,
    seen: NDArray[np.bool_],
    T_cam_base: Array,
    camera: CameraModel,
    max_iterations: int,
    xtol_mm: float,
) -> tuple[Array, Array]:
    """Levenberg-Marquardt on every point at once; returns points (N, 3) and residuals.

    The points are independent, so each has its own (3, 3) normal equations and its own damping;
    all are solved in one batched call per iteration.
    """
    N = p.shape[0]
    r, J = _residuals(p, q, seen, T_cam_base, camera)
    cost = np.sum(r**2, axis=(1, 2))
    lam = np.full(N, 1e-6)
    for _ in range(max_iterations):
        Jf = J.reshape(N, -1, 3)
        H = np.einsum("nki,nkj->nij", Jf, Jf)
        g = np.einsum("nki,nk->ni", Jf, r.reshape(N, -1))
        # Marquardt's scaling keeps the damping invariant to the units of each coordinate.
        H_damped = H + lam[:, None, None] * (H * np.eye(3))
        step = -np.linalg.solve(H_damped, g[..., None])[..., 0]
        p_try = p + step
        r_try, J_try = _residuals(p_try, q, seen, T_cam_base, camera)
        cost_try = np.sum(r_try**2, axis=(1, 2))
        better = cost_try <= cost
        p = np.where(better[:, None], p_try, p)
        r = np.where(better[:, None, None], r_try, r)
        J = np.where(better[:, None, None, None], J_try, J)
        cost = np.where(better, cost_try, cost)
        lam = np.where(better, np.maximum(lam / 10, 1e-12), lam * 10)
        if np.all(np.linalg.norm(step, axis=1) <= xtol_mm * (1 + np.linalg.norm(p, axis=1))):
            break
    return p, r


def triangulate(
    q_px: Sequence[ArrayLike],
    T_base_cam: Sequence[ArrayLike],
    camera: CameraModel,
    *,
    min_ray_angle_deg: float = 0.1,
    max_iterations: int = 30,
    xtol_mm: float = 1e-12,
) -> TriangulationResult:
    """Triangulate corners seen by one camera from two or more poses (three-view fusion).

    docs/method.md, "Measuring with the calibration": a linear start, the least-squares midpoint of
    the undistorted rays, then a Levenberg-Marquardt refinement of the summed squared
    reprojection error of each point over every view that sees it, through the lens distortion
    (``cv2.projectPoints`` model).

    Parameters
    ----------
    q_px : V sequences of (N, 2) float, px
        The corners detected in each view, the same N corners in the same order in every view;
        a row of NaN marks a corner not seen in that view.
    T_base_cam : V of (4, 4) float
        Each view's camera pose, ``T_base_end(encoders_j) @ X``: maps ``cam`` into ``base``.
    camera : CameraModel
        The intrinsics with lens distortion (``cv2.projectPoints`` model).
    min_ray_angle_deg : float, degrees
        Smallest parallax accepted. The default, 0.1 deg, is about one pixel at f = 570 px:
        below it a one-pixel error moves a point by about its own distance.
    max_iterations : int
        Cap on the refinement's iterations.
    xtol_mm : float
        The refinement stops once every step is below ``xtol_mm * (1 + |P|)``.

    Returns
    -------
    TriangulationResult

    Raises
    ------
    InputError
        Shapes that do not match, half-NaN pixels, infinite values.
    GeometryError
        Fewer than two views, a corner seen in fewer than two, rays closer to parallel than
        ``min_ray_angle_deg``, or a point behind a camera that sees it.
    """
    camera = _checked_camera(camera)
    q, T, seen = _validate_views(q_px, T_base_cam)
    n_views = seen.sum(axis=0)
    if np.any(n_views < 2):
        few = np.flatnonzero(n_views < 2)
        raise GeometryError(
            f"corners {few.tolist()} are seen in fewer than two views: each corner needs two"
        )
    N = q.shape[1]
    if N == 0:
        return TriangulationResult(np.empty((0, 3)), np.empty(0), np.empty(0), n_views)

    d = _rays_base(q, seen, T, camera)
    angle_deg = np.degrees(_max_ray_angle_rad(d))
    if np.any(angle_deg < min_ray_angle_deg):
        worst = int(np.argmin(angle_deg))
        raise GeometryError(
            f"rays too close to parallel: corner {worst} has a largest ray angle of "
            f"{angle_deg[worst]:.4g} deg, below min_ray_angle_deg = {min_ray_angle_deg:g} deg; "
            "move the eye further between views (larger pitch/yaw steps)"
        )

    p0 = _midpoint(d, seen, T[:, :3, 3])
    T_cam_base = np.stack([invert(Tj) for Tj in T])
    p, r = _refine(p0, q, seen, T_cam_base, camera, max_iterations, xtol_mm)

    depth = np.stack([p @ Tj[2, :3] + Tj[2, 3] for Tj in T_cam_base])
    if np.any(seen & (depth <= 0)):
        j, i = np.argwhere(seen & (depth <= 0))[0]
        raise GeometryError(
            f"corner {i} triangulates behind camera {j} ({depth[j, i]:.4g} mm): "
            "check the poses and the corner order of the views"
        )
    rms_px = np.sqrt(np.sum(r**2, axis=(1, 2)) / n_views)
    return TriangulationResult(p, rms_px, angle_deg, n_views)


def _skew(v: Array) -> Array:
    """(..., 3, 3) cross-product matrices ``[v]_x`` of (..., 3) vectors: ``[v]_x w = v x w``."""
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


@dataclass(frozen=True)
class PointErrors:
    """First-order error model of triangulated points: what moves them, and by how much.

    The corners' own noise is independent from point to point; every other source (X, a
    view's pose) moves all the points together, so it also correlates them, which is what a
    function of several points (a distance between two corners) needs.

    Attributes
    ----------
    independent_mm2 : (N, 3, 3) mm^2, ``base``
        Each point's covariance from its own corners' noise, ``sigma^2 H^-1``.
    sensitivities : tuple of (N, 3, k) arrays, mm per unit of the source
        Per shared source, each point's derivative ``dP/dtheta``.
    source_covariances : tuple of (k, k) arrays
        Per shared source, the covariance of ``theta``.
    sources : tuple of str
        Per shared source, what it is ("hand-eye", "encoders view 1", "pose view 0").
    residual_sq_px2 : (N,) px^2
        Per point, the expected sum over its views of its squared reprojection residuals
        after the refinement: ``sigma^2 (2V - 3)`` from its corners, plus each source's share
        that no point can absorb (the views' rays no longer meet).
    """

    independent_mm2: Array
    sensitivities: tuple[Array, ...]
    source_covariances: tuple[Array, ...]
    sources: tuple[str, ...]
    residual_sq_px2: Array | None = None

    @property
    def covariances(self) -> Array:
        """(N, 3, 3) mm^2: each point's covariance from every source."""
        cov = self.independent_mm2.copy()
        for D, C in zip(self.sensitivities, self.source_covariances):
            cov += D @ C @ np.transpose(D, (0, 2, 1))
        return cov

    def covariance_of(self, weights: ArrayLike) -> Array:
        """(M, M) covariance of M linear functions of the points, ``f_m = sum_i w_mi . P_i``
        (a distance between two corners, linearised, is one).

        Parameters
        ----------
        weights : (M, N, 3), per function and point, the weight of the point's coordinates.
        """
        w = np.asarray(weights, dtype=float)
        out = np.einsum("mni,nij,lnj->ml", w, self.independent_mm2, w)
        for D, C in zip(self.sensitivities, self.source_covariances):
            g = np.einsum("mni,nik->mk", w, D)
            out = out + g @ C @ g.T
        return np.asarray(out, dtype=np.float64)


def point_covariances(
    q_px: Sequence[ArrayLike],
    T_base_end: Sequence[ArrayLike],
    X: ArrayLike,
    camera: CameraModel,
    **kwargs: Any,
) -> Array:
    """(N, 3, 3) covariance, mm^2 in ``base``, of each corner triangulated with ``X``: the
    :attr:`PointErrors.covariances` of :func:`point_errors` (the same arguments)."""
    return point_errors(q_px, T_base_end, X, camera, **kwargs).covariances


def point_errors(
    q_px: Sequence[ArrayLike],
    T_base_end: Sequence[ArrayLike],
    X: ArrayLike,
    camera: CameraModel,
    *,
    corner_sigma_px: float,
    X_covariance: ArrayLike | None = None,
    joint_angles_rad: Sequence[tuple[float, float]] | None = None,
    joint_sigma_rad: float = 0.0,
    view_covariances: Sequence[ArrayLike] | None = None,
    min_ray_angle_deg: float = 0.1,
    points_base_mm: ArrayLike | None = None,
    X_head_covariance: ArrayLike | None = None,
    head_view_twists: Sequence[ArrayLike] | None = None,
) -> PointErrors:
    """How each corner triangulated with ``X`` moves with each error source, and by how much.

    First-order propagation of independent error sources into the refined points,
    through the implicit function theorem at the refinement's optimum: with ``J_j`` the
    Jacobian of view j's pixels w.r.t. the point and ``H = sum_j J_j^T J_j`` (Gauss-Newton),
    a source theta moves the point by ``dP/dtheta = -H^-1 sum_j J_j^T dr_j/dtheta``
    (docs/method.md, "Measuring with the calibration"). The terms in the residuals times
    second derivatives are dropped; they grow with the corner noise, and at 0.1 px of it
    change the corners' and encoders' parts by under 1e-3 and the hand-eye part by under 1e-2
    of central differences of :func:`triangulate`
    (tests/calibration/test_point_covariance.py). The sources:

    - the corners: each pixel coordinate with standard deviation ``corner_sigma_px``, which
      gives ``sigma^2 H^-1``;
    - the hand-eye X: ``X_covariance`` (6, 6) over [w (rad), t (mm)], with the rotation
      perturbed on the left, ``R = Exp(w) R_X`` in the end frame, and t additive (the
      parametrisation of ``calibration.json``'s ``hand_eye_covariance``);
    - the joint angles of each view (pitch, yaw; ``T_base_end = Rot_y(yaw) Rot_x(pitch)``),
      each with ``joint_sigma_rad`` (the encoder's quantisation, delta / sqrt(12));
    - the pose reading of each view (a robot's): ``view_covariances[j]`` (6, 6) over
      [rho (rad), kappa (mm)] of ``T_base_end_j = [Exp(rho) R, t + kappa]``, both in the
      pose's parent frame (X's parametrisation, and the refinement's of a robot reading);
      independent between views;
    - X with a calibrated head's parameters, in place of X alone: ``X_head_covariance``
      (6 + k, 6 + k), X as ``X_covariance`` then the k parameters, and
      ``head_view_twists[j]`` (6, k), how each parameter moves view j's ``T_base_end`` in
      the [rho, kappa] of ``view_covariances``. The head's parameters move every view at
      once, and correlate with X.

    Parameters
    ----------
    q_px : V of (N, 2) px, the corners per view (NaN rows: not seen).
    T_base_end : V of (4, 4), the end pose of each view.
    X : (4, 4) ``T_end_cam``.
    camera : the intrinsics with lens distortion.
    joint_angles_rad : V of (pitch, yaw), needed when ``joint_sigma_rad`` > 0.
    view_covariances : V of (6, 6), optional; see the sources above.
    points_base_mm : (N, 3) mm, ``base``, optional
        The points :func:`triangulate` gave for these views and X, when the caller has them;
        triangulated here otherwise.

    Returns
    -------
    PointErrors
        The corners' part per point and, per other source, every point's derivative.
    """
    X = np.asarray(X, dtype=float)
    camera = _checked_camera(camera)
    T_be = [_as_pose(T, f"T_base_end[{j}]") for j, T in enumerate(T_base_end)]
    if joint_sigma_rad > 0 and (joint_angles_rad is None or len(joint_angles_rad) != len(T_be)):
        raise InputError("joint_angles_rad must give (pitch, yaw) for every view")
    C_views = [] if view_covariances is None else \
        [np.asarray(C, dtype=float) for C in view_covariances]
    if view_covariances is not None and len(C_views) != len(T_be):
        raise InputError(f"view_covariances: {len(C_views)} for {len(T_be)} views")
    for j, C in enumerate(C_views):
        if C.shape != (6, 6) or not np.all(np.isfinite(C)):
            raise InputError(f"view_covariances[{j}] must be a finite (6, 6) matrix, got "
                             f"shape {C.shape}")
    T_base_cam = [T @ X for T in T_be]
    if points_base_mm is None:
        p = triangulate(q_px, T_base_cam, camera,
                        min_ray_angle_deg=min_ray_angle_deg).points_base_mm
    else:
        p = np.asarray(points_base_mm, dtype=float)
    q, _, seen = _validate_views(q_px, T_base_cam)
    n = p.shape[0]
    if n == 0:
        return PointErrors(np.empty((0, 3, 3)), (), (), (), np.empty(0))

    # Per view: the pixels' Jacobian w.r.t. the camera-frame point, dq/dp_cam (N, 2, 3), and
    # the camera-frame point's w.r.t. a twist of the camera pose, T_base_cam Exp(delta) with
    # delta = [w; v] in the camera frame: p_cam moves by [p_cam]_x w - v, (N, 3, 6).
    R_X, t_X = X[:3, :3], X[:3, 3]
    H = np.zeros((n, 3, 3))
    dq_ddelta = []
    J_views = []
    for j, T in enumerate(T_base_cam):
        T_cam_base = invert(T)
        _, dq_dpcam, J = _project_cam_jacobians(p, T_cam_base, camera)
        mask = seen[j][:, None, None]
        J = np.where(mask, J, 0.0)
        p_cam = p @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
        dpcam_ddelta = np.concatenate([_skew(p_cam), np.broadcast_to(-np.eye(3), (n, 3, 3))],
                                      axis=2)
        dq_ddelta.append(np.where(mask, dq_dpcam @ dpcam_ddelta, 0.0))
        J_views.append(J)
        H += np.transpose(J, (0, 2, 1)) @ J
    H_inv = np.linalg.inv(H)
    # The residuals' projector, per point over its stacked views' pixels (N, 2V, 2V): a
    # source moving the pixels by G leaves residuals -(I - J H^-1 J^T) G after the refinement.
    J_all = np.concatenate(J_views, axis=1)
    residual_projector = np.eye(J_all.shape[1]) - J_all @ H_inv @ np.transpose(J_all, (0, 2, 1))
    n_seen = seen.sum(axis=0)
    residual_sq = corner_sigma_px**2 * (2.0 * n_seen - 3.0)
    sensitivities: list[Array] = []
    covariances: list[Array] = []
    names: list[str] = []

    def add(name: str, maps: dict[int, Array], C: Array) -> None:
        """A source of covariance C that moves view j's camera by the twist ``maps[j] @
        theta`` (camera frame)."""
        nonlocal residual_sq
        C = np.asarray(C, dtype=np.float64)
        k = C.shape[0]
        D = sum(-H_inv @ (np.transpose(J_views[j], (0, 2, 1)) @ dq_ddelta[j]) @ M
                for j, M in maps.items())
        G = np.zeros((n, J_all.shape[1], k))
        for j, M in maps.items():
            G[:, 2 * j:2 * j + 2] = dq_ddelta[j] @ M
        residual_sq = residual_sq + np.einsum("nab,nbk,kl,nal->n", residual_projector, G, C, G)
        sensitivities.append(np.asarray(D, dtype=np.float64))
        covariances.append(C)
        names.append(name)

    # A change of an end-frame twist [w_end; v_end] of T_base_end (or of X's own left
    # perturbation) seen as a twist of the camera: the adjoint of inv(X).
    ad_inv_X = np.zeros((6, 6))
    ad_inv_X[:3, :3] = R_X.T
    ad_inv_X[3:, :3] = -R_X.T @ _skew(t_X)
    ad_inv_X[3:, 3:] = R_X.T

    # X' = [Exp(w) R_X, t_X + dt] = X Exp([R_X^T w; R_X^T dt]) to first order.
    dX = np.zeros((6, 6))
    dX[:3, :3] = R_X.T
    dX[3:, 3:] = R_X.T
    if X_head_covariance is not None:
        C_joint = np.asarray(X_head_covariance, dtype=float)
        twists = [np.asarray(G, dtype=float) for G in (head_view_twists or [])]
        k = C_joint.shape[0] - 6
        if len(twists) != len(T_be) or any(G.shape != (6, k) for G in twists):
            raise InputError(f"head_view_twists: one (6, {k}) per view for a "
                             f"{C_joint.shape} X_head_covariance")
        add("hand-eye and head",
            {j: np.hstack([dX, ad_inv_X @ np.kron(np.eye(2), T_be[j][:3, :3].T) @ G])
             for j, G in enumerate(twists)}, C_joint)
    elif X_covariance is not None:
        add("hand-eye", {j: dX for j in range(len(T_be))}, np.asarray(X_covariance, float))

    if joint_sigma_rad > 0:
        e_x, e_y = np.eye(3)[0], np.eye(3)[1]
        for j in range(len(T_be)):
            R_be = T_be[j][:3, :3]
            # Rot_y(yaw) Rot_x(pitch + h) = T_base_end Exp(h e_x); Rot_y(yaw + h) Rot_x(pitch)
            # = Exp(h e_y) T_base_end = T_base_end Exp(h R_be^T e_y): end-frame rotations.
            w_end = np.column_stack([e_x, R_be.T @ e_y])
            add(f"encoders view {j}", {j: ad_inv_X[:, :3] @ w_end},
                joint_sigma_rad**2 * np.eye(2))

    for j, C_view in enumerate(C_views):
        # [Exp(rho) R, t + kappa] = T_base_end Exp([R^T rho; R^T kappa]): an end-frame twist.
        R_be = T_be[j][:3, :3]
        add(f"pose view {j}", {j: ad_inv_X @ np.kron(np.eye(2), R_be.T)}, C_view)
    return PointErrors(np.asarray(corner_sigma_px**2 * H_inv, dtype=np.float64),
                       tuple(sensitivities), tuple(covariances), tuple(names),
                       np.asarray(residual_sq, dtype=np.float64))


def axes_meeting_point(T_frame_cam: Sequence[ArrayLike]) -> Array:
    """(3,) mm: the point nearest, in least squares, to every view's optical axis.

    Views of one target look at it, so this is where they look. ``T_frame_cam`` are the
    views' (4, 4) poses in any one frame; the point is in that frame.

    Raises
    ------
    GeometryError : fewer than two views, or axes all parallel (no point is nearest).
    """
    poses = [_as_pose(T, "T_frame_cam") for T in T_frame_cam]
    if len(poses) < 2:
        raise GeometryError(f"the views' axes need at least two views, got {len(poses)}")
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for T in poses:
        d = T[:3, 2]
        P = np.eye(3) - np.outer(d, d)  # removes the part along the axis
        A += P
        b += P @ T[:3, 3]
    if np.linalg.cond(A) > 1e8:
        raise GeometryError("the views' optical axes are parallel: they do not look at one "
                            "point")
    return np.asarray(np.linalg.solve(A, b), dtype=np.float64)


def widest_view_sets(T_frame_cam: Sequence[ArrayLike], size: int = 3,
                     count: int = 3) -> list[tuple[int, ...]]:
    """Up to ``count`` disjoint sets of ``size`` views with the widest ray angles at the
    point they look at (:func:`axes_meeting_point`), best first.

    A set's score is its smallest pairwise angle between the rays from the point to the
    views' centres: the parallax its worst pair triangulates with. Sets are picked greedily,
    each from the views the earlier ones left.
    """
    from itertools import combinations

    poses = [_as_pose(T, "T_frame_cam") for T in T_frame_cam]
    if size < 2 or len(poses) < size:
        raise GeometryError(f"sets of {size} views need at least {max(size, 2)} views, got "
                            f"{len(poses)}")
    p = axes_meeting_point(poses)
    rays = np.array([T[:3, 3] - p for T in poses])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    angle = np.arccos(np.clip(rays @ rays.T, -1.0, 1.0))
    free = set(range(len(poses)))
    out: list[tuple[int, ...]] = []
    while len(out) < count and len(free) >= size:
        if len(free) <= EXHAUSTIVE_VIEWS:
            best = max(combinations(sorted(free), size),
                       key=lambda s: min(angle[i, j] for i, j in combinations(s, 2)))
        else:
            best = _grown_set(angle, sorted(free), size)
        out.append(tuple(sorted(best)))
        free -= set(best)
    return out


# Up to this many views every set is tried (C(40, 3) = 9880); beyond, sets are grown from the
# widest pair (O(n^2)): a capture from a bag holds hundreds of views.
EXHAUSTIVE_VIEWS = 40


def _grown_set(angle: Array, free: list[int], size: int) -> tuple[int, ...]:
    """The widest pair of ``free`` views, then each next view the one whose smallest angle
    to those chosen is largest; then each member in turn replaced by the view that widens
    the set most, until none does (the widest pair is seldom in the widest triple: on a
    circle it is a diameter, the triple an equilateral)."""
    sub = angle[np.ix_(free, free)]
    i, j = np.unravel_index(int(np.argmax(sub)), sub.shape)
    chosen = [int(i), int(j)]
    while len(chosen) < size:
        worst = np.min(sub[:, chosen], axis=1)
        worst[chosen] = -1.0
        chosen.append(int(np.argmax(worst)))

    def score(members: list[int]) -> float:
        return float(min(sub[a, b] for a in members for b in members if a < b))

    for _ in range(10 * size):  # each pass widens the set or stops; a bound all the same
        best, improved = score(chosen), False
        for slot in range(size):
            others = chosen[:slot] + chosen[slot + 1:]
            worst = np.min(sub[:, others], axis=1)
            worst[chosen] = -1.0
            k = int(np.argmax(worst))
            if min(worst[k], score(others)) > best + 1e-12:
                chosen[slot], best, improved = k, min(worst[k], score(others)), True
        if not improved:
            break
    return tuple(free[k] for k in chosen)
