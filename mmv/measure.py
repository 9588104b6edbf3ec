"""``mmv measure``: three-view motion stereo of a dataset's measure triples, and its file.

docs/method.md, "Measuring with the calibration" (paper sec. 4): with the board fixed, the camera
visits the stations of a triple; ``T_base_cam_j = T_base_end(encoders_j) @ X``; each corner is
triangulated from every view that sees it (:func:`mmv.calibration.triangulation.triangulate`)
and the board is scored by the paper's M and D (:func:`mmv.calibration.metrics.board_metrics`),
with a RANSAC plane reported beside the TLS one. The output is ``measurement.json``,
format ``mmv-measurement/1`` (docs/formats.md). Frames and units: ``docs/conventions.md``.

A symmetric board's views take the corner order of the calibration's board: the board pose
the calibration predicts in each view (:func:`board_prediction`) picks the order, and a view
it cannot pick one for is refused (:func:`orders_from_board`). Each triple is checked against
the calibration: its corner distances against the spread its error model predicts
(:func:`check_triple`); a triple that does not fit gives a warning.

A triple whose board is not found, or whose views are too close to triangulate, is a result
with its reason; the other triples go on. Bad input (files, cameras that do not match) raises
:class:`InputError`.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.board_pose import BoardPose, board_pose_in_other_order
from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import INPUT_TOLERANCE, rigid_defect
from mmv.calibration.chi2 import chi2_isf, chi2_sf
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.geometry import homogeneous, invert
from mmv.calibration.metrics import (
    DEFAULT_RANSAC_THRESHOLD_MM,
    BoardMetrics,
    board_metrics,
    fit_plane_ransac,
)
from mmv.calibration.orientation import board_turns, order_from_prediction
from mmv.calibration.triangulation import (
    PointErrors,
    point_errors,
    triangulate,
    widest_view_sets,
)
from mmv.errors import GeometryError, InputError, OutputError
from mmv.formats.calibration_file import MEASUREMENT_FORMAT, Calibration
from mmv.formats.dataset import Dataset, Station, dataset_sha256, read_image
from mmv.formats.files import read_json, write_bytes_atomic
from mmv.optional import load_open3d
from mmv.pipeline import Observation, Timings, board_not_found, joint_prior, observe

Array = NDArray[np.float64]


# Intrinsics read back from JSON round-trip exactly; this only absorbs a rewrite through
# another tool that prints fewer digits.
_K_TOLERANCE_PX = 1e-6
_DIST_TOLERANCE = 1e-9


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


@dataclass(frozen=True)
class TripleResult:
    """What one ``measure`` triple of a dataset gave.

    Attributes
    ----------
    index : int
        Position in the dataset's ``measure`` list.
    stations : tuple of str
        Each station's place in the manifest (``"measure[0].stations[1]"``), for messages.
    station_failures : tuple of str
        Per station, why the board was not found there ("" when it was).
    measurement : BoardMeasurement or None
        None when the triple failed.
    failure : str
        Why the triple could not be measured ("" when it was).
    """

    index: int
    stations: tuple[str, ...]
    station_failures: tuple[str, ...]
    measurement: BoardMeasurement | None
    failure: str = ""

    @property
    def ok(self) -> bool:
        """Whether the triple was measured."""
        return self.measurement is not None

    @property
    def views_used(self) -> tuple[int, ...]:
        """The indices of the triple's views that were usable."""
        return tuple(j for j, f in enumerate(self.station_failures) if not f)


@dataclass(frozen=True)
class MeasureRun:
    """Everything ``mmv measure`` produced.

    ``timings.steps`` holds seconds per step ("read images", "corner detection",
    "board pose (PnP)", "triangulation and metrics", "total").
    """

    triples: tuple[TripleResult, ...]
    calibration: Calibration
    board: Board
    timings: Timings
    frame: str = "base"  # where the points are: base, or end eye-to-hand
    # Where a symmetric board's corner order came from ("" for a board whose pattern fixes it).
    order_from: str = ""
    warnings: tuple[str, ...] = ()  # what says the results may not be what they seem

    @property
    def detection_share(self) -> float:
        """Fraction of the total time spent in corner detection."""
        total = self.timings.steps.get("total", 0.0)
        return self.timings.steps.get("corner detection", 0.0) / total if total > 0 else 0.0


@dataclass(frozen=True)
class WorstPoint:
    """One weak corner, for the summary: where it is and why it is weak."""

    triple: int
    corner: int
    column: int
    row: int
    reprojection_rms_px: float
    M_mm: float
    max_ray_angle_deg: float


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


def point_uncertainty(observations: Sequence[Observation], measurement: BoardMeasurement,
                      calibration: Calibration, dataset: Dataset,
                      min_ray_angle_deg: float = 0.1,
                      fit: CalibrationFit | None = None) -> PointUncertainty:
    """The 1-sigma ellipsoid of every corner of a measured triple (docs/method.md, "Measuring").

    Propagates the corner noise, X's covariance (when the calibration has one: method refine),
    the encoders' quantisation (delta / sqrt(12) per joint, pitch/yaw stations) and a robot's
    pose noise (end-pose stations: the calibration's estimate, ``fit.robot_*``, else the
    platform's figures) through :func:`mmv.calibration.triangulation.point_errors`.
    """
    q = [o.q_px for o in observations]
    sources = ["corners"]
    sigma = calibration.corner_sigma_px
    if sigma is None or sigma <= 0:
        sigma = corner_sigma_from_pnp(observations)
    C = calibration.covariance
    if C is not None:
        sources.append("hand-eye")
    eye_to_hand = dataset.setup == "eye_to_hand"
    angles, joint_sigma = None, 0.0
    view_covariances: list[Array] | None = None
    if dataset.encoder_resolution_deg and all(o.station.pitch_deg is not None
                                              for o in observations):
        joint_sigma = float(np.radians(dataset.encoder_resolution_deg) / np.sqrt(12))
        if eye_to_hand:
            # The view pose is the reading's inverse, no longer two angles: its noise as a
            # view pose's, pitch turning about the end's x, yaw about the base's y.
            view_covariances = [_view_covariance(o.T_base_end, _encoder_noise(o, joint_sigma),
                                                 inverted=True) for o in observations]
        else:
            angles = [(float(np.radians(o.station.pitch_deg or 0.0)),
                       float(np.radians(o.station.yaw_deg or 0.0))) for o in observations]
        sources.append("encoders")
    robot_sigma = None
    if all(o.station.end_pose is not None for o in observations):
        robot_sigma = robot_pose_sigma(dataset, fit)
        rot_rad, tra_mm = np.radians(robot_sigma[0]), robot_sigma[1]
        S = np.diag([rot_rad**2] * 3 + [tra_mm**2] * 3)
        view_covariances = [_view_covariance(o.T_base_end, S, inverted=eye_to_hand)
                            for o in observations]
        sources.append("robot poses")
    camera = calibration.camera
    assert camera is not None  # measure_dataset refuses a calibration without one
    errors = point_errors(q, [o.T_base_end for o in observations], calibration.X, camera,
                          corner_sigma_px=float(sigma), X_covariance=C,
                          joint_angles_rad=angles, joint_sigma_rad=joint_sigma if angles else 0.0,
                          view_covariances=view_covariances,
                          min_ray_angle_deg=min_ray_angle_deg,
                          points_base_mm=measurement.points_base_mm)
    cov = errors.covariances
    axes = np.sqrt(np.clip(np.linalg.eigvalsh(cov), 0, None))[:, ::-1]
    return PointUncertainty(cov, axes, float(sigma), tuple(sources), robot_sigma, errors)


def corner_sigma_from_pnp(observations: Sequence[Observation]) -> float:
    """The corner noise, px, of views whose calibration gives none: from their board poses'
    residuals. A view's PnP fits 6 numbers to its 2M pixel coordinates, so ``rms^2 2M / (2M -
    6)`` estimates sigma^2, and it owes nothing to X or the views' readings, which the
    reprojection residuals of the triangulation do: with those, a wrong X would widen the
    sigma it is checked against (:func:`check_triple`)."""
    sq, dof = 0.0, 0
    for o in observations:
        if o.pnp_rms_px is None or o.q_px is None:
            continue
        m2 = 2 * len(o.q_px)
        sq += o.pnp_rms_px**2 * m2
        dof += m2 - 6
    return float(np.sqrt(sq / dof)) if dof > 0 else 0.0


def robot_pose_sigma(dataset: Dataset, fit: CalibrationFit | None) -> tuple[float, float]:
    """(rotation deg, translation mm), 1 sigma per axis, of a robot's pose readings: the
    calibration's estimate (``robot_noise``, method refine), else the platform's figures
    (``rotation_precision_deg``, ``translation_precision_mm``, 0.1 mm by default: the
    refinement's prior, docs/formats.md)."""
    if fit is not None and fit.robot_rotation_deg is not None and \
            fit.robot_translation_mm is not None:
        return fit.robot_rotation_deg, fit.robot_translation_mm
    # The refinement's own prior of the same dataset: the declared figures, or the encoder's
    # angle sigma where a robot dataset declares only encoder_resolution_deg.
    prior = joint_prior(dataset)
    return float(np.degrees(prior.rotation_rad)), float(prior.translation_mm)


def _encoder_noise(o: Observation, joint_sigma_rad: float) -> Array:
    """(6, 6) noise of a pan/tilt reading ``T_base_end = [Exp(rho) R, t + kappa]``: pitch
    turns it by ``R e_x`` (about the end's x), yaw by ``e_y`` (the base's y)."""
    assert o.station.pitch_deg is not None and o.station.yaw_deg is not None
    R = o.station.T_base_end[:3, :3]
    axes = np.column_stack([R[:, 0], np.array([0.0, 1.0, 0.0])])
    S = np.zeros((6, 6))
    S[:3, :3] = joint_sigma_rad**2 * axes @ axes.T
    return S


def _view_covariance(T_view: Array, S: Array, inverted: bool) -> Array:
    """(6, 6) noise of a view pose ``[Exp(rho) R, t + kappa]`` from its reading's ``S``:
    the reading's own, or eye-to-hand (the view pose its inverse) carried through the
    inversion (:func:`mmv.calibration.map_problem.reading_noise_map`, as the refinement
    does)."""
    if not inverted:
        return S
    from mmv.calibration.map_problem import reading_noise_map

    M = reading_noise_map(T_view)
    return np.asarray(M @ S @ M.T, dtype=np.float64)


@dataclass(frozen=True)
class CalibrationFit:
    """What ``calibration.json`` says of its session beyond X, for measuring (docs/formats.md,
    refine's fields; all None for other methods).

    Attributes
    ----------
    T_view_board : (4, 4) or None
        ``T_base_board``: the board in ``base`` (in ``end`` eye-to-hand, where the board rides).
    robot_rotation_deg, robot_translation_mm : float or None
        ``robot_noise``: the robot's pose noise the refinement estimated, 1 sigma per axis.
    """

    T_view_board: Array | None = None
    robot_rotation_deg: float | None = None
    robot_translation_mm: float | None = None
    dataset_sha256: str | None = None  # of the dataset.json it was calibrated from


def read_calibration_fit(calibration: Calibration) -> CalibrationFit:
    """The :class:`CalibrationFit` of a calibration read from its file (``calibration.path``);
    empty for one made in memory. Each field is checked as it is read (InputError naming it).
    """
    path = Path(calibration.path)
    if not path.is_file():
        return CalibrationFit()
    raw = read_json(path, "calibration file")
    T = None
    board = raw.get("T_base_board")
    if board is not None:
        if not isinstance(board, dict) or not _numbers_of(board.get("R"), (3, 3)) or \
                not _numbers_of(board.get("t_mm"), (3,)):
            raise InputError(f"{path}: T_base_board: must be {{\"R\": 3x3, \"t_mm\": 3}} "
                             "finite numbers")
        T = homogeneous(np.array(board["R"], float), np.array(board["t_mm"], float))
        defect = rigid_defect(T, INPUT_TOLERANCE)
        if defect:
            raise InputError(f"{path}: T_base_board: not a rigid transform: {defect}")
    rotation = translation = None
    noise = raw.get("robot_noise")
    if noise is not None:
        if not isinstance(noise, dict):
            raise InputError(f"{path}: robot_noise: must be an object")
        values = []
        for key in ("rotation_deg", "translation_mm"):
            v = noise.get(key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or \
                    not np.isfinite(v) or v < 0:
                raise InputError(f"{path}: robot_noise.{key}: must be a number >= 0")
            values.append(float(v))
        rotation, translation = values
    source = raw.get("dataset")
    sha = source.get("sha256") if isinstance(source, dict) else None
    return CalibrationFit(T, rotation, translation, sha if isinstance(sha, str) else None)


def _numbers_of(value: object, shape: tuple[int, ...]) -> bool:
    """Whether ``value`` is finite JSON numbers (no booleans) of ``shape``."""
    def numbers(v: object) -> bool:
        if isinstance(v, list):
            return all(numbers(e) for e in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if not numbers(value):
        return False
    a = np.array(value, dtype=float)
    return a.shape == shape and bool(np.all(np.isfinite(a)))


def board_prediction(dataset: Dataset, calibration: Calibration, fit: CalibrationFit,
                     detector: str = DEFAULT_DETECTOR, workers: int = 2
                     ) -> tuple[Array | None, str]:
    """Where the calibration puts the board, ``T_view_board`` (4, 4) in the view poses' frame
    (``base``, ``end`` eye-to-hand), and where that came from ("" and None: nowhere).

    ``calibration.json``'s ``T_base_board`` (refine) where the calibration was made from this
    dataset (its ``dataset.sha256``) or the dataset has no views of its own, else the
    calibration's view of it:
    the dataset's groups observed as the calibration observed them
    (:func:`mmv.pipeline.observe`, so a symmetric board takes the order it took there), each
    station giving ``T_view @ X @ T_cam_board``; the one nearest the others (the medoid, by
    the RMS distance of the board's corners) is taken, so that one bad view does not decide.
    """
    has_views = any(s.image is not None or s.board_pose is not None
                    for g in dataset.groups for s in g)
    # The file's board is this dataset's only where the calibration was made from it: a new
    # capture (the board moved, or turned) is ordered by its own groups where it has them.
    same = fit.dataset_sha256 is not None and fit.dataset_sha256 == dataset_sha256(dataset)
    if fit.T_view_board is not None and (same or not has_views):
        return fit.T_view_board, f"{Path(calibration.path).name}'s T_base_board"
    if not has_views:
        return None, ""
    camera = calibration.camera
    assert camera is not None  # measure_dataset puts the dataset's camera in
    observed = observe(dataset.groups, dataset, camera, Timings(), detector, workers,
                       board_required=False)
    poses = [o.T_base_end @ calibration.X @ o.T_cam_board
             for g in observed for o in g if o.T_cam_board is not None]
    if not poses:
        return None, ""
    p = dataset.board.corners_mm()
    corners = np.array([p @ T[:3, :3].T + T[:3, 3] for T in poses])
    spread = np.sqrt(np.mean(np.sum((corners[:, None] - corners[None]) ** 2, axis=3), axis=2))
    return poses[int(np.argmin(spread.sum(axis=1)))], "the calibration's views of the board"


def orders_from_board(observations: tuple[tuple[Observation, ...], ...], board: Board,
                      X: Array, T_view_board: Array) -> tuple[tuple[Observation, ...], ...]:
    """Every view of a symmetric board in the corner order of the calibration's board.

    The motions of a triple fix its views' orders relative to one another only
    (:mod:`mmv.calibration.orientation`); the board pose the calibration predicts in view j,
    ``inv(T_view_j @ X) @ T_view_board``, picks the one of the board's turns
    (:func:`~mmv.calibration.orientation.board_turns`) that puts the board as predicted
    (:func:`~mmv.calibration.orientation.order_from_prediction`). A view it cannot pick one
    for is refused with the reason, never measured with a guessed order.
    """
    p = board.corners_mm()
    turns = board_turns(board.inner_corners)
    out = []
    for triple in observations:
        views = []
        for o in triple:
            if o.q_px is None or o.T_cam_board is None:
                views.append(o)
                continue
            assert o.ids is not None and len(o.ids) == len(p)  # a chessboard is seen whole
            pose = BoardPose(o.T_cam_board, o.pnp_rms_px or 0.0)
            candidates = [o.T_cam_board if k == 0 else
                          board_pose_in_other_order(pose, p[perm], p).T_cam_board
                          for k, perm in enumerate(turns)]
            k, reason = order_from_prediction(candidates, invert(o.T_base_end @ X) @ T_view_board)
            if k is None:
                views.append(replace(o, T_cam_board=None, q_px=None, ids=None, p_board_mm=None,
                                     pnp_rms_px=None, failure=reason))
            else:
                views.append(replace(o, q_px=o.q_px[turns[k]], T_cam_board=candidates[k]))
        out.append(tuple(views))
    return tuple(out)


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


def check_camera(dataset: Dataset, calibration: Calibration) -> None:
    """Refuse a calibration whose camera is not the dataset's.

    X is only valid with the intrinsics it was estimated with, so the calibration's camera is
    the one used; it must have the dataset's image size and, when ``dataset.json`` states
    intrinsics, the same K and distortion.
    """
    cam = calibration.camera
    manifest = dataset.root / "dataset.json"
    if cam is None:
        if dataset.camera is None:
            raise InputError(f"{calibration.path}: camera: null (it was made from board poses "
                             f"alone), and {manifest} names no camera either: measuring needs "
                             "the intrinsics")
        return
    first = next((s for t in dataset.measure for s in t if s.image is not None), None)
    if first is not None and first.image is not None:
        h, w = read_image(first.image, first.where).shape[:2]
        if (w, h) != tuple(cam.image_size):
            raise InputError(
                f"{calibration.path}: camera.image_size: {cam.image_size[0]}x"
                f"{cam.image_size[1]}, but {first.where}.image of {manifest} is {w}x{h}: "
                "the calibration belongs to another camera"
            )
    ds = dataset.camera
    if ds is None:
        return
    if tuple(ds.image_size) != tuple(cam.image_size):
        raise InputError(
            f"{calibration.path}: camera.image_size: {cam.image_size[0]}x{cam.image_size[1]} "
            f"does not match {manifest} camera.image_size {ds.image_size[0]}x{ds.image_size[1]}"
        )
    dK = float(np.abs(ds.K - cam.K).max())
    if dK > _K_TOLERANCE_PX:
        raise InputError(
            f"{calibration.path}: camera.K differs from {manifest} camera.K by up to "
            f"{dK:.4g} px: the calibration was made with other intrinsics; recalibrate"
        )
    n = max(ds.dist.size, cam.dist.size)
    dd = float(np.abs(np.pad(ds.dist, (0, n - ds.dist.size)) -
                      np.pad(cam.dist, (0, n - cam.dist.size))).max())
    if dd > _DIST_TOLERANCE:
        raise InputError(
            f"{calibration.path}: camera.dist differs from {manifest} camera.dist by up to "
            f"{dd:.4g}: the calibration was made with other intrinsics; recalibrate"
        )


# --stations auto: this many disjoint triples at most, each of the widest ray angles left.
AUTO_TRIPLES = 3


def with_stations(dataset: Dataset, specs: Sequence[str], X: ArrayLike) -> Dataset:
    """``dataset`` measuring stations of its calibration groups in place of its measure
    triples (``mmv measure --stations``).

    Parameters
    ----------
    dataset : the dataset; its ``groups`` give the stations.
    specs : each a set of two or more stations, ``"I,J,K"``, a station named by its index in
        dataset order over every group (0 the first group's first) or as ``G:S`` (group G,
        station S); or the one word ``"auto"``: up to AUTO_TRIPLES disjoint triples of
        stations with images whose rays meet at the widest angles where the views look
        (:func:`mmv.calibration.triangulation.widest_view_sets`), by the views' poses
        ``T_view @ X``.
    X : (4, 4) the calibration's hand-eye.
    """
    stations = [s for g in dataset.groups for s in g]
    by_name = {f"{gi}:{si}": s for gi, g in enumerate(dataset.groups) for si, s in enumerate(g)}
    if list(specs) == ["auto"]:
        usable = [s for s in stations if s.image is not None]
        if len(usable) < 3:
            raise InputError(f"--stations auto: the dataset has {len(usable)} stations with "
                             "images; a triple needs 3")
        X = np.asarray(X, dtype=np.float64)
        sets = widest_view_sets([dataset.view_pose(s) @ X for s in usable], 3, AUTO_TRIPLES)
        return replace(dataset, measure=tuple(tuple(usable[i] for i in t) for t in sets))
    if "auto" in specs:
        raise InputError("--stations: auto picks every triple; give it alone")
    triples = []
    for spec in specs:
        chosen = []
        for token in spec.split(","):
            token = token.strip()
            if token in by_name:
                chosen.append(by_name[token])
            elif token.isdigit() and int(token) < len(stations):
                chosen.append(stations[int(token)])
            else:
                raise InputError(f"--stations {spec!r}: {token!r} is no station: give 0.."
                                 f"{len(stations) - 1} (dataset order) or G:S (group G, "
                                 "station S), or auto")
        if len(chosen) < 2 or len({id(s) for s in chosen}) < len(chosen):
            raise InputError(f"--stations {spec!r}: give two or more different stations")
        triples.append(tuple(chosen))
    return replace(dataset, measure=tuple(triples))


def _check_measure_triples(dataset: Dataset) -> None:
    manifest = dataset.root / "dataset.json"
    if not dataset.measure:
        raise InputError(
            f"{manifest}: measure: the dataset has no measure triples; name stations of its "
            "groups with --stations I,J,K (or --stations auto), add triples (docs/formats.md) "
            "or simulate with --measure N"
        )
    for triple in dataset.measure:
        for s in triple:
            if s.image is None:
                raise InputError(
                    f"{manifest}: {s.where}.image: missing; measure triangulates corners, so "
                    "its stations need images (a board_pose has no corners)"
                )


def measure_dataset(
    dataset: Dataset,
    calibration: Calibration,
    *,
    detector: str = DEFAULT_DETECTOR,
    workers: int = 2,
    min_ray_angle_deg: float = 0.1,
    ransac_threshold_mm: float = DEFAULT_RANSAC_THRESHOLD_MM,
    ransac_seed: int = 0,
    fit: CalibrationFit | None = None,
) -> MeasureRun:
    """The whole of ``mmv measure``: detect, triangulate and score every measure triple.

    Parameters
    ----------
    dataset : Dataset
        Its ``measure`` triples (two or more stations each, with images) are measured.
    calibration : Calibration
        X and the camera it was estimated with.
    detector, workers
        Corner detector and detection threads, as for calibration. With ``"saddle"`` on a
        chessboard, each triple's later views are predicted from its first
        (:func:`observe_predicted`).
    min_ray_angle_deg, ransac_threshold_mm, ransac_seed
        See :func:`measure_triple`.
    fit : CalibrationFit, optional
        What the calibration says beyond X (its board pose, the robot's noise); read from
        ``calibration.path`` when left out (:func:`read_calibration_fit`).

    Returns
    -------
    MeasureRun
        One :class:`TripleResult` per triple, in dataset order; failed triples carry their
        reason. Its ``warnings`` say where the calibration does not fit the views
        (:func:`check_triple`), or a symmetric board's order could not be tied to it.

    Raises
    ------
    InputError
        No measure triples, stations without images, a camera that does not match, unreadable
        images, a malformed calibration field, or a board found in no image at all.
    """
    t_start = time.perf_counter()
    timings = Timings()
    _check_measure_triples(dataset)
    setup = calibration.setup
    if setup != dataset.setup:
        raise InputError(f"{calibration.path}: setup: {setup!r}, but "
                         f"{dataset.root / 'dataset.json'} is {dataset.setup!r}")
    check_camera(dataset, calibration)
    fit = read_calibration_fit(calibration) if fit is None else fit
    if calibration.camera is None:  # made from board poses: the dataset's camera (checked)
        calibration = replace(calibration, camera=dataset.camera)
    if detector == "saddle" and dataset.board.type == "chessboard":
        observations = observe_predicted(dataset, calibration, timings, workers)
    else:
        observations = observe(dataset.measure, dataset, calibration.camera, timings, detector,
                               workers)
    warnings: list[str] = []
    T_view_board, order_from = None, ""
    if dataset.board.symmetric or fit.T_view_board is not None:
        t0 = time.perf_counter()
        T_view_board, order_from = board_prediction(dataset, calibration, fit, detector,
                                                    workers)
        timings.add("board pose of the calibration", time.perf_counter() - t0)
    if dataset.board.symmetric:
        if T_view_board is None:
            order_from = "each triple's own views"
            warnings.append(
                "symmetric board: the calibration gives no board pose (no T_base_board, and "
                "the dataset has no calibration views), so each triple's corner ids are its "
                "own and may be turned against the board's; calibrate with refine, or use a "
                "board with one odd and one even count")
        else:
            observations = orders_from_board(observations, dataset.board, calibration.X,
                                             T_view_board)
    t0 = time.perf_counter()
    t_uncertainty = 0.0
    results = []
    for index, obs in enumerate(observations):
        failures = tuple(o.failure if o.q_px is None else "" for o in obs)
        found = [o for o in obs if o.q_px is not None]
        where = tuple(o.station.where for o in obs)
        measurement, failure = None, ""
        if len(found) < 2:
            missing = ", ".join(str(j) for j, f in enumerate(failures) if f)
            reason = next(f for f in failures if f)
            failure = (f"board not found or refused in stations {missing} ({reason}); a "
                       "triple needs it in at least two")
        else:
            ids, found = common_corners(found)
            try:
                if len(ids) < 4:
                    raise GeometryError(f"only {len(ids)} corners are seen in every view; a "
                                        "triple needs at least 4")
                measurement = measure_triple(
                    [o.q_px for o in found if o.q_px is not None],
                    [o.T_base_end for o in found], calibration.X,
                    calibration.camera, dataset.board, min_ray_angle_deg=min_ray_angle_deg,
                    ransac_threshold_mm=ransac_threshold_mm, ransac_seed=ransac_seed, ids=ids)
            except GeometryError as e:
                failure = str(e)
            else:
                t_u = time.perf_counter()
                measurement = replace(measurement, uncertainty=point_uncertainty(
                    found, measurement, calibration, dataset, min_ray_angle_deg, fit))
                check = check_triple(measurement, dataset.board, len(found), T_view_board)
                measurement = replace(measurement, check=check)
                t_uncertainty += time.perf_counter() - t_u
                if check is not None and not check.fits:
                    warnings.append(misfit_warning(index, measurement, check))
        results.append(TripleResult(index, where, failures, measurement, failure))
    timings.add("triangulation and metrics", time.perf_counter() - t0 - t_uncertainty)
    timings.add("uncertainty", t_uncertainty)
    timings.add("total", time.perf_counter() - t_start)
    return MeasureRun(tuple(results), calibration, dataset.board, timings,
                      dataset.measure_frame, order_from, tuple(warnings))


def misfit_warning(index: int, measurement: BoardMeasurement, check: TripleCheck) -> str:
    """The words of a triple that does not fit its calibration (:func:`check_triple`)."""
    rms = float(np.sqrt(np.mean(measurement.reprojection_rms_px**2)))
    return (f"triple {index}: the calibration does not fit these views: against what its "
            f"uncertainty predicts, the distances between neighbouring corners scatter "
            f"{check.ratio:.1f}x as much (M_mean {measurement.metrics.M_mean_mm:.2f} mm) and "
            f"the reprojection residuals are {check.reprojection_ratio:.1f}x as large ({rms:.2f} "
            f"px RMS), where a right calibration stays under {CHECK_RATIO_LIMIT:.1f}x: is X "
            "this rig's, and are the intrinsics, the square size and the poses' units this "
            "dataset's?")


def observe_predicted(dataset: Dataset, calibration: Calibration, timings: Timings,
                      workers: int = 2) -> tuple[tuple[Observation, ...], ...]:
    """The measure triples observed with their later views predicted, not searched.

    Each triple's first station is detected (``"saddle"`` detector) and its board pose solved;
    with X and the encoders that pose puts every corner in the triple's other views,
    ``T_cam_j_board = inv(V_j X) V_1 X T_cam_1_board`` (V the view pose,
    :meth:`Dataset.view_pose`), and those corners are refined there
    (:func:`mmv.calibration.corners.detect_predicted`), searched for only where the checks
    fail. A triple whose first station has no board has its other stations searched.
    """
    from mmv.calibration.camera import project_from
    from mmv.calibration.geometry import invert

    camera, X, board = calibration.camera, calibration.X, dataset.board
    assert camera is not None  # measure_dataset puts the dataset's camera in
    triples = dataset.measure
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        # Every image is read at once, so that the later views' decoding overlaps the first
        # views' detection; a bad image raises where observe would have read it.
        reading = {s.image: pool.submit(read_image, s.image, s.where, camera.image_size)
                   for t in triples for s in t if s.image is not None}

        def read(stations: Sequence[Station]) -> dict[Path, NDArray[np.uint8]]:
            t0 = time.perf_counter()
            out = {}
            for s in stations:
                assert s.image is not None  # _check_measure_triples: every station has one
                out[s.image] = reading[s.image].result()
            timings.add("read images", time.perf_counter() - t0)
            return out

        firsts = observe(tuple(t[:1] for t in triples), dataset, camera, timings, "saddle",
                         workers, read([t[0] for t in triples]), board_required=False)
        rest_images = read([s for t in triples for s in t[1:]])
    predicted = {}
    p_board = board.corners_mm()
    for triple, (first,) in zip(triples, firsts):
        if first.T_cam_board is None:
            continue
        T_base_board = first.T_base_end @ X @ first.T_cam_board
        for s in triple[1:]:
            T_cam_board = invert(dataset.view_pose(s) @ X) @ T_base_board
            predicted[id(s)] = project_from(T_cam_board, p_board, camera)
    rest = observe(tuple(t[1:] for t in triples), dataset, camera, timings, "saddle", workers,
                   rest_images, predicted=predicted, board_required=False)
    out = tuple(f + r for f, r in zip(firsts, rest))
    if not any(o.q_px is not None for triple in out for o in triple):
        raise InputError(board_not_found(dataset, sum(len(t) for t in triples)))
    return out


def common_corners(found: Sequence[Observation]) -> tuple[NDArray[np.int64],
                                                        list[Observation]]:
    """The corner ids every view saw, and the views cut down to them (same order)."""
    ids = found[0].ids
    assert ids is not None  # a found view has its corners' ids
    for o in found[1:]:
        assert o.ids is not None
        ids = np.intersect1d(ids, o.ids)
    cut = []
    for o in found:
        assert o.ids is not None and o.q_px is not None and o.p_board_mm is not None
        keep = np.isin(o.ids, ids)
        cut.append(replace(o, q_px=o.q_px[keep], ids=o.ids[keep],
                           p_board_mm=o.p_board_mm[keep]))
    return ids, cut


def worst_points(run: MeasureRun, by: str = "rms", n: int = 5) -> list[WorstPoint]:
    """The ``n`` weakest corners over all measured triples, by reprojection RMS or by M.

    Parameters
    ----------
    by : "rms" (largest reprojection RMS) or "M" (largest in-plane deviation ``M_i``).
    """
    if by not in ("rms", "M"):
        raise InputError(f"worst_points: by must be 'rms' or 'M', got {by!r}")
    cols = run.board.inner_corners[0]
    points = []
    for t in run.triples:
        if t.measurement is None:
            continue
        m = t.measurement
        assert m.ids is not None  # measure_dataset measures by ids
        for i, corner in enumerate(m.ids):
            points.append(WorstPoint(t.index, int(corner), int(corner % cols), int(corner // cols),
                                     float(m.reprojection_rms_px[i]),
                                     float(m.metrics.M_mm[i]), float(m.max_ray_angle_deg[i])))
    key = (lambda w: w.reprojection_rms_px) if by == "rms" else (lambda w: np.nan_to_num(w.M_mm))
    return sorted(points, key=key, reverse=True)[:n]


def _floats(a: ArrayLike) -> list | float | None:
    """Nested lists of floats for JSON, NaN as null (the writer refuses NaN)."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        return None if np.isnan(arr) else float(arr)
    return [_floats(v) for v in arr]


def _triple_json(t: TripleResult) -> dict:
    out: dict = {"index": t.index}
    m = t.measurement
    if m is None:
        out.update(points_mm=None, metrics=None)
    else:
        bm, rp = m.metrics, m.ransac
        out["points_mm"] = _floats(m.points_base_mm)
        out["ids"] = None if m.ids is None else [int(i) for i in m.ids]
        out["metrics"] = {"M_max_mm": bm.M_max_mm, "M_mean_mm": bm.M_mean_mm,
                          "D_max_mm": bm.D_max_mm, "D_mean_mm": bm.D_mean_mm}
        out["reprojection_rms_px"] = _floats(m.reprojection_rms_px)
        out["max_ray_angle_deg"] = _floats(m.max_ray_angle_deg)
        out["M_mm"] = _floats(bm.M_mm)
        out["plane_distance_mm"] = _floats(bm.plane_distance_mm)
        out["plane"] = {"fit": "tls", "normal": _floats(bm.plane_normal),
                        "point_mm": _floats(bm.plane_point_mm)}
        out["ransac_plane"] = {
            "D_max_mm": rp.D_max_mm, "D_mean_mm": rp.D_mean_mm,
            "threshold_mm": rp.threshold_mm, "n_inliers": rp.n_inliers,
            "inliers": [bool(v) for v in rp.inliers], "normal": _floats(rp.normal),
            "point_mm": _floats(rp.point_mm), "angle_to_tls_deg": rp.angle_to_tls_deg}
        if m.uncertainty is not None:
            u = m.uncertainty
            out["uncertainty"] = {
                "sources": list(u.sources), "corner_sigma_px": u.corner_sigma_px,
                **({} if u.robot_sigma is None else {"robot_sigma": {
                    "rotation_deg": u.robot_sigma[0], "translation_mm": u.robot_sigma[1]}}),
                "sigma_axes_mm": [_floats(a) for a in u.sigma_axes_mm],
                "covariance_mm2": [_floats(c) for c in u.covariance_mm2]}
        if m.check is not None:
            c = m.check
            out["calibration_check"] = {
                "fits": c.fits, "edge_ratio": c.ratio, "edges": c.edges,
                "reprojection_ratio": c.reprojection_ratio, "limit": CHECK_RATIO_LIMIT,
                "p_value": c.p_value,
                "board_rms_mm": c.board_rms_mm}
    out["views_used"] = list(t.views_used)
    out["stations"] = [{"where": w, "board_found": not f, **({"failure": f} if f else {})}
                       for w, f in zip(t.stations, t.station_failures)]
    out["failure"] = t.failure
    return out


def measurement_json(run: MeasureRun) -> dict:
    """The ``mmv-measurement/1`` record of a run (docs/formats.md), with the added fields.

    Beside the required ``points_mm`` and ``metrics`` each triple carries the per-corner
    ``reprojection_rms_px``, ``max_ray_angle_deg`` and ``M_mm``, the TLS ``plane``, the
    ``ransac_plane`` with its own D, the stations and a ``failure`` ("" when measured; a failed
    triple has ``points_mm`` and ``metrics`` null so the list keeps the dataset's order), its
    ``calibration_check`` (:func:`check_triple`); beside the triples, ``warnings`` and, for a
    symmetric board, where its corner order came from (``board.corner_order_from``).
    """
    cal = run.calibration
    return {
        "format": MEASUREMENT_FORMAT,
        "frame": run.frame,
        "calibration": {"path": str(cal.path), "method": cal.method},
        "board": {"inner_corners": list(run.board.inner_corners),
                  "square_mm": run.board.square_mm,
                  **({"corner_order_from": run.order_from} if run.order_from else {})},
        "warnings": list(run.warnings),
        "triples": [_triple_json(t) for t in run.triples],
        "timings_s": {k: round(v, 6) for k, v in run.timings.steps.items()},
    }


def check_ply_name(path: Path) -> None:
    """InputError unless ``path`` names a PLY file (checked before any work is done)."""
    if Path(path).suffix.lower() != ".ply":
        raise InputError(f"{path}: --ply: the file name must end in .ply")


def ply_bytes(run: MeasureRun) -> tuple[bytes, int]:
    """The measured corners of every triple as one PLY point cloud, written by Open3D, and
    the number of points.

    Open3D writes only to a file name, so it writes into a private temporary folder, and the
    caller writes the bytes where they belong (:func:`mmv.formats.files.write_bytes_atomic`): a full
    disk is then one error, never a 0-byte cloud reported as written.
    """
    o3d = load_open3d("--ply")
    points = [t.measurement.points_base_mm for t in run.triples if t.measurement is not None]
    if not points:
        raise GeometryError("no triple was measured, so there is no point to write")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(points)))
    with tempfile.TemporaryDirectory(prefix="mmv-ply-") as folder:
        tmp = os.path.join(folder, "points.ply")
        if not o3d.io.write_point_cloud(tmp, cloud) or not os.path.getsize(tmp):
            raise OutputError("Open3D could not write the point cloud")
        with open(tmp, "rb") as f:
            return f.read(), len(cloud.points)


def write_ply(path: Path, run: MeasureRun) -> int:
    """Write the measured corners of every triple as one point cloud (:func:`ply_bytes`),
    atomically. Returns the number of points written."""
    check_ply_name(path)
    data, n = ply_bytes(run)
    write_bytes_atomic(Path(path), data)
    return n


def format_measurement(run: MeasureRun, n_worst: int = 5) -> str:
    """The summary ``mmv measure`` prints: the metrics per triple, the weakest corners, time."""
    cal = run.calibration
    assert cal.camera is not None  # measure_dataset refuses a calibration without one
    w, h = cal.camera.image_size
    cols, rows = run.board.inner_corners
    out = [f"{len(run.triples)} measure triples; board {cols}x{rows} inner corners of "
           f"{run.board.square_mm:g} mm; calibration {cal.path} ({cal.method}), camera {w}x{h}; "
           f"points in the {run.frame} frame, mm",
           "  triple  views  M_max_mm  M_mean_mm  D_max_mm  D_mean_mm  |  RANSAC D_max_mm  "
           "D_mean_mm  inliers"]
    for t in run.triples:
        m = t.measurement
        if m is None:
            out.append(f"  {t.index:6d}  failed: {t.failure}")
            continue
        bm, rp = m.metrics, m.ransac
        n = m.points_base_mm.shape[0]
        out.append(f"  {t.index:6d}  {len(t.views_used):5d}  {bm.M_max_mm:8.3f}  "
                   f"{bm.M_mean_mm:9.3f}  {bm.D_max_mm:8.3f}  {bm.D_mean_mm:9.3f}  |  "
                   f"{rp.D_max_mm:15.3f}  {rp.D_mean_mm:9.3f}  {rp.n_inliers:3d}/{n}")
    n_ok = sum(t.ok for t in run.triples)
    out.append(f"  {n_ok} of {len(run.triples)} triples measured")
    for t in run.triples:
        u = t.measurement.uncertainty if t.measurement is not None else None
        if u is None:
            continue
        depth = u.sigma_axes_mm[:, 0]
        robot = "" if u.robot_sigma is None else \
            f"; robot {u.robot_sigma[0]:.3g} deg, {u.robot_sigma[1]:.3g} mm"
        out.append(f"  triple {t.index}: each corner's 1-sigma position ellipsoid, mm (from "
                   f"{', '.join(u.sources)}; corner noise {u.corner_sigma_px:.3f} px{robot}): "
                   f"longest semi-axis median {np.median(depth):.2f} mm, max "
                   f"{depth.max():.2f} mm; shortest median {np.median(u.sigma_axes_mm[:, 2]):.3f} "
                   "mm")
        c = t.measurement.check if t.measurement is not None else None
        if c is not None:
            board = "" if c.board_rms_mm is None else \
                f"; {c.board_rms_mm:.2f} mm RMS from the calibration's board"
            out.append(f"  triple {t.index}: corner distances scatter {c.ratio:.2f}x their "
                       f"predicted sigma, residuals {c.reprojection_ratio:.2f}x ("
                       f"{'fits' if c.fits else 'does not fit'} the calibration{board})")
    if run.order_from:
        out.append(f"  symmetric board: corner order from {run.order_from}")
    for by, title in (("rms", "reprojection RMS"), ("M", "M")):
        worst = worst_points(run, by, n_worst)
        if not worst:
            continue
        out.append(f"Worst corners by {title}:")
        out += [f"  triple {p.triple} corner {p.corner:3d} (column {p.column}, row {p.row}): "
                f"RMS {p.reprojection_rms_px:.3f} px, M {p.M_mm:.3f} mm, "
                f"ray angle {p.max_ray_angle_deg:.3f} deg" for p in worst]
    total = run.timings.steps.get("total", 0.0)
    parts = [f"{k} {v:.3f} s ({100 * v / total:.0f}%)" for k, v in run.timings.steps.items()
             if k != "total" and total > 0]
    out.append(f"Time: {total:.3f} s: " + ", ".join(parts))
    return "\n".join(out)
