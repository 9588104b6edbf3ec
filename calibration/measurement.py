"""Measuring a board by motion stereo, as computation: triangulate its corners from the views
the calibration places, score them by the paper's M and D with a RANSAC plane beside the TLS
one (docs/method.md, "Measuring with the calibration"; paper sec. 4), propagate every noise
source to each point's 1-sigma ellipsoid, and check a measured board against the error model
of the calibration it was measured with. Frames and units: ``docs/conventions.md``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.chi2 import chi2_isf, chi2_sf
from mmv.calibration.map_problem import reading_noise_map
from mmv.calibration.metrics import (
    DEFAULT_RANSAC_THRESHOLD_MM,
    BoardMetrics,
    board_metrics,
    fit_plane_ransac,
)
from mmv.calibration.triangulation import PointErrors, triangulate
from mmv.errors import InputError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RansacPlaneMetrics:
    """D against the RANSAC plane instead of the TLS plane, to show what outliers do.

    Attributes
    ----------
    D_max_mm, D_mean_mm : float, mm
        Largest and mean absolute distance of all corners to the RANSAC plane (refitted by
        TLS on its inliers, :func:`mmv.calibration.metrics.fit_plane_ransac`).
    n_inliers : int
        Corners within ``threshold_mm`` of the best three-point plane.
    inliers : (N,) bool
    threshold_mm : float, mm
        The inlier distance used.
    normal : (3,) float, unit, ``base``
    point_mm : (3,) float, mm, ``base``
    angle_to_tls_deg : float, degrees
        Angle between this plane's normal and the TLS plane's.
    """

    D_max_mm: float
    D_mean_mm: float
    n_inliers: int
    inliers: NDArray[np.bool_]
    threshold_mm: float
    normal: Array
    point_mm: Array
    angle_to_tls_deg: float


@dataclass(frozen=True)
class BoardMeasurement:
    """One board triangulated from two or more views, and its quality.

    Attributes
    ----------
    points_base_mm : (N, 3) float, mm, ``base``
        The corners measured, in ascending id order: every corner of a chessboard (row-major
        board order, docs/conventions.md), the ChArUco corners all views saw.
    reprojection_rms_px : (N,) float, px
        Per corner, the RMS reprojection error over the views that see it.
    max_ray_angle_deg : (N,) float, degrees
        Per corner, the largest angle between its rays: its parallax (small means weak depth).
    metrics : BoardMetrics
        The paper's M and D (TLS plane), with the per-corner ``M_mm``.
    ransac : RansacPlaneMetrics
        D against the robust plane, beside the TLS one.
    """

    points_base_mm: Array
    reprojection_rms_px: Array
    max_ray_angle_deg: Array
    metrics: BoardMetrics
    ransac: RansacPlaneMetrics
    uncertainty: PointUncertainty | None = None
    ids: NDArray[np.int64] | None = None  # (N,) board corner id of each point
    check: TripleCheck | None = None  # how well the board fits the calibration


@dataclass(frozen=True)
class TripleCheck:
    """Whether a measured board fits the calibration it was measured with (:func:`check_triple`).

    Attributes
    ----------
    ratio : float
        ``sqrt(mean_e d_e^2 / sigma_e^2)`` over the grid's edges (neighbouring corners):
        ``d = |P_i - P_j| - s`` in mm against its 1 sigma from every source of the points'
        error model. About 1 or less when the calibration fits.
    reprojection_ratio : float
        ``sqrt(sum r^2 / E[sum r^2])``: the triple's reprojection residuals over those its
        error model expects (corner noise and what X's and the poses' errors leave).
    edges : int
        How many edges were compared.
    board_rms_mm : float or None, mm
        RMS distance of the points to the corners of the board the calibration predicts
        (:func:`board_prediction`); None without one.
    """

    ratio: float
    reprojection_ratio: float
    edges: int
    board_rms_mm: float | None = None

    @property
    def fits(self) -> bool:
        """Whether both scatters are within what the calibration explains."""
        return max(self.ratio, self.reprojection_ratio) <= CHECK_RATIO_LIMIT

    @property
    def p_value(self) -> float:
        """A bound on the chance of the larger ratio were the calibration right and its
        sigmas ``CHECK_SIGMA_SLACK`` times too small (:data:`CHECK_RATIO_LIMIT`)."""
        worst = max(self.ratio, self.reprojection_ratio)
        return chi2_sf(1, (worst / CHECK_SIGMA_SLACK) ** 2)


@dataclass(frozen=True)
class PointUncertainty:
    """How far to trust each corner: its 1-sigma ellipsoid (first-order propagation).

    Attributes
    ----------
    covariance_mm2 : (N, 3, 3) float, mm^2, ``base``
    sigma_axes_mm : (N, 3) float, mm
        The ellipsoid's semi-axes (square roots of the covariance's eigenvalues), largest
        first; the largest lies close to the viewing direction (depth).
    corner_sigma_px : float, px
        The corner noise used: the calibration's estimate, else one from the residuals of
        this triple's board poses (:func:`corner_sigma_from_pnp`).
    sources : tuple of str
        What the covariance includes: "corners", "hand-eye", "encoders", "robot poses".
    robot_sigma : (rotation deg, translation mm) or None
        The robot's pose noise used, 1 sigma per axis: the calibration's estimate
        (``robot_noise``), else the platform's figures.
    errors : PointErrors or None
        The error model the covariance is made of (per source, every point's derivative),
        for functions of several points.
    """

    covariance_mm2: Array
    sigma_axes_mm: Array
    corner_sigma_px: float
    sources: tuple[str, ...]
    robot_sigma: tuple[float, float] | None = None
    errors: PointErrors | None = None


def measure_triple(
    q_px: Sequence[ArrayLike],
    T_base_end: Sequence[ArrayLike],
    X: ArrayLike,
    camera: CameraModel,
    board: Board,
    *,
    min_ray_angle_deg: float = 0.1,
    ransac_threshold_mm: float = DEFAULT_RANSAC_THRESHOLD_MM,
    ransac_seed: int = 0,
    ids: ArrayLike | None = None,
) -> BoardMeasurement:
    """Triangulate one board from its views and score it (docs/method.md, "Measuring").

    Parameters
    ----------
    q_px : V of (N, 2) float, px
        The board's corners in each view, row-major board order, ``N = columns * rows``.
    T_base_end : V of (4, 4) float
        The end pose of each view, from the encoders (paper eq. 4).
    X : (4, 4) float
        The hand-eye transform ``T_end_cam``.
    camera : CameraModel
        The intrinsics X was calibrated with.
    board : Board
        Inner corners and square size (mm).
    min_ray_angle_deg : float, degrees
        Smallest parallax accepted (see :func:`~mmv.calibration.triangulation.triangulate`).
    ransac_threshold_mm : float, mm
        Inlier distance of the robust plane.
    ransac_seed : int
        Seeds RANSAC's random trials (:func:`~mmv.calibration.metrics.fit_plane_ransac`).
    ids : (N,) int, optional
        The board corner id of each row of ``q_px`` (a partly seen ChArUco board); all
        ``columns * rows`` ids in order when left out.

    Returns
    -------
    BoardMeasurement

    Raises
    ------
    GeometryError
        Fewer than two views, or views too close to triangulate (the message gives the ray
        angle).
    """
    X = np.asarray(X, dtype=float)
    T_base_cam = [np.asarray(T, dtype=float) @ X for T in T_base_end]
    tri = triangulate(q_px, T_base_cam, camera, min_ray_angle_deg=min_ray_angle_deg)
    p = tri.points_base_mm
    ids = np.arange(board.n_corners) if ids is None else np.asarray(ids, dtype=np.int64)
    if ids.shape != (len(p),):
        raise InputError(f"ids: {ids.shape[0]} ids for {len(p)} corners")
    # The metrics take the whole grid, NaN where a corner was not measured.
    grid = np.full((board.n_corners, 3), np.nan)
    grid[ids] = p
    full = board_metrics(grid, board.inner_corners, board.square_mm)
    metrics = replace(full, M_mm=full.M_mm[ids], plane_distance_mm=full.plane_distance_mm[ids])
    plane = fit_plane_ransac(p, ransac_threshold_mm, seed=ransac_seed)
    abs_d = np.abs(plane.distance_mm)
    # atan2 rather than arccos: arccos loses half its digits for the near-equal normals of
    # clean data.
    angle = np.arctan2(np.linalg.norm(np.cross(plane.normal, metrics.plane_normal)),
                       abs(float(plane.normal @ metrics.plane_normal)))
    ransac = RansacPlaneMetrics(
        D_max_mm=float(abs_d.max()),
        D_mean_mm=float(abs_d.mean()),
        n_inliers=int(plane.inliers.sum()),
        inliers=plane.inliers,
        threshold_mm=float(ransac_threshold_mm),
        normal=plane.normal,
        point_mm=plane.point_mm,
        angle_to_tls_deg=float(np.degrees(angle)),
    )
    return BoardMeasurement(p, tri.reprojection_rms_px, tri.max_ray_angle_deg, metrics, ransac,
                            ids=ids)


# A triple fits its calibration unless its corner distances, or its reprojection residuals,
# scatter so much that even were the points' predicted sigmas CHECK_SIGMA_SLACK times too
# small the chance of it would be below CHECK_P_VALUE. Each ratio^2 is a mean of squared
# Gaussians of mean 1 (to first order), however they correlate: a convex combination of
# independent chi-square variables on one degree of freedom, whose tail beyond 1.54 is never
# above a single one's (Szekely and Bakirov 2003), so P(ratio^2 > x) <= P(chi2_1 > x). The
# slack is the honesty the error model shows in simulation (actual over predicted error
# 0.7-1.1, ``python -m mmv.eval.bench_measure --honesty``). Together: a ratio above
# 1.5 sqrt(10.83) = 4.9 warns; a right calibration stays under 2.2 there, an X moved by 100 mm
# or turned by 5 deg gives 4-1000.
CHECK_SIGMA_SLACK = 1.5


CHECK_P_VALUE = 1e-3


CHECK_RATIO_LIMIT = CHECK_SIGMA_SLACK * float(np.sqrt(chi2_isf(1, CHECK_P_VALUE)))


def grid_edges(ids: NDArray[np.int64], board: Board) -> NDArray[np.int64]:
    """(E, 2) positions in ``ids`` of every pair of measured grid neighbours (right, down)."""
    cols, rows = board.inner_corners
    where = {int(i): k for k, i in enumerate(ids)}
    pairs = []
    for k, i in enumerate(ids):
        c, r = int(i) % cols, int(i) // cols
        for j, ok in ((int(i) + 1, c + 1 < cols), (int(i) + cols, r + 1 < rows)):
            if ok and j in where:
                pairs.append((k, where[j]))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def check_triple(measurement: BoardMeasurement, board: Board, views: int,
                 T_view_board: Array | None = None) -> TripleCheck | None:
    """How well a measured board fits the calibration it was measured with.

    Two signs of a wrong X, intrinsics or pose reading, each against what the points' error
    model (:class:`~mmv.calibration.triangulation.PointErrors`) expects of a right one:

    - the distance between neighbouring corners is the board's square ``s`` whatever the
      calibration, and a wrong one bends the triangulated board: ``d = |P_i - P_j| - s``
      against its sigma, each source's correlation between the two corners included (a
      shared error that moves both alike leaves their distance). Each edge is compared with
      its own sigma, not all through their joint covariance: the model's correlations are
      first order and its corner noise independent, and the joint form puts its weight on
      the combinations they predict best (on pan/tilt sessions ten times its mean on a true
      X), while each edge's own sigma is what the model gets right;
    - the views' rays no longer meet: the reprojection residuals (``views`` per corner)
      against their expected sum (``PointErrors.residual_sq_px2``). Where the rays meet at
      a degree (pan/tilt) a turned X bends the board mostly in depth, where its sigma is
      large, and leaves residuals ten times the usual.

    None without an uncertainty or an edge.
    """
    u = measurement.uncertainty
    ids = measurement.ids
    if u is None or u.errors is None or ids is None:
        return None
    edges = grid_edges(ids, board)
    if not len(edges):
        return None
    P = measurement.points_base_mm
    diff = P[edges[:, 0]] - P[edges[:, 1]]
    length = np.linalg.norm(diff, axis=1)
    d = length - board.square_mm
    direction = diff / length[:, None]
    weights = np.zeros((len(edges), len(P), 3))
    rows = np.arange(len(edges))
    weights[rows, edges[:, 0]] = direction
    weights[rows, edges[:, 1]] = -direction
    variance = np.diag(u.errors.covariance_of(weights))
    ratio = float(np.sqrt(np.mean(d**2 / np.maximum(variance, 1e-300))))
    expected = u.errors.residual_sq_px2
    assert expected is not None  # point_errors gives it
    residual = views * float(np.sum(measurement.reprojection_rms_px**2))
    reprojection = float(np.sqrt(residual / max(float(expected.sum()), 1e-300)))
    rms = None
    if T_view_board is not None:
        predicted = board.corners_mm(ids) @ T_view_board[:3, :3].T + T_view_board[:3, 3]
        rms = float(np.sqrt(np.mean(np.sum((P - predicted) ** 2, axis=1))))
    return TripleCheck(ratio, reprojection, len(edges), rms)


def view_pose_noise(T_view: Array, S: Array, inverted: bool) -> Array:
    """(6, 6) noise of a view pose ``[Exp(rho) R, t + kappa]`` from its reading's ``S``:
    the reading's own, or eye-to-hand (the view pose its inverse) carried through the
    inversion (:func:`mmv.calibration.map_problem.reading_noise_map`, as the refinement
    does)."""
    if not inverted:
        return S
    M = reading_noise_map(T_view)
    return np.asarray(M @ S @ M.T, dtype=np.float64)
