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

import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.board_pose import BoardPose, board_pose_in_other_order
from mmv.calibration.boards import Board
from mmv.calibration.camera import project_from
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.geometry import invert
from mmv.calibration.kinematics import Chain
from mmv.calibration.measurement import (
    CHECK_RATIO_LIMIT,
    BoardMeasurement,
    PointUncertainty,
    TripleCheck,
    check_triple,
    measure_triple,
)
from mmv.calibration.metrics import (
    DEFAULT_RANSAC_THRESHOLD_MM,
)
from mmv.calibration.orientation import board_turns, order_from_prediction
from mmv.calibration.triangulation import (
    point_errors,
    widest_view_sets,
)
from mmv.errors import GeometryError, InputError
from mmv.formats.calibration_file import Calibration, CalibrationFit, read_calibration_fit
from mmv.formats.dataset import Dataset, Station, dataset_sha256, read_image, with_chain
from mmv.pipeline import Observation, Timings, board_not_found, observe
from mmv.scene import Ruler, SceneOptions, ScenePoints, measure_pixels, measure_scene
from mmv.session import preload
from mmv.view_noise import view_noise

Array = NDArray[np.float64]


# Intrinsics read back from JSON round-trip exactly; this only absorbs a rewrite through
# another tool that prints fewer digits.
_K_TOLERANCE_PX = 1e-6


_DIST_TOLERANCE = 1e-9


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
    # --scene: per measure group, what its views show (mmv.scene.ScenePoints).
    scenes: tuple[ScenePoints, ...] = ()
    # --pixel: per measure group, the marked pixels and their distances (mmv.scene.Ruler).
    rulers: tuple[Ruler, ...] = ()

    @property
    def detection_share(self) -> float:
        """Fraction of the total time spent in corner detection."""
        total = self.timings.steps.get("total", 0.0)
        return self.timings.steps.get("corner detection", 0.0) / total if total > 0 else 0.0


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
    sigma = calibration.corner_sigma_px
    if sigma is None or sigma <= 0:
        sigma = corner_sigma_from_pnp(observations)
    noise = view_noise(observations, calibration, dataset, fit)
    camera = calibration.camera
    assert camera is not None  # measure_dataset refuses a calibration without one
    errors = point_errors(q, [o.T_base_end for o in observations], calibration.X, camera,
                          corner_sigma_px=float(sigma), min_ray_angle_deg=min_ray_angle_deg,
                          points_base_mm=measurement.points_base_mm,
                          **noise.point_error_sources(calibration.covariance))
    cov = errors.covariances
    axes = np.sqrt(np.clip(np.linalg.eigvalsh(cov), 0, None))[:, ::-1]
    return PointUncertainty(cov, axes, float(sigma), ("corners", *noise.sources),
                            noise.robot_sigma, errors)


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


def chain_warnings(dataset: Dataset, chain: Chain) -> list[str]:
    """What the calibrated head cannot do for these measure stations: correct a backlash
    where they do not record from which side each joint came."""
    if not any(j.backlash_deg > 0 for j in chain.joints):
        return []
    blind = [s.where for g in dataset.measure for s in g
             if s.end_pose is None and s.approach is None]
    if not blind:
        return []
    backlash = ", ".join(f"{j.name} {j.backlash_deg:.3g} deg" for j in chain.joints
                         if j.backlash_deg > 0)
    return [f"{len(blind)} measure station(s) ({blind[0]}, ...) record no approach, so the "
            f"head's backlash ({backlash}) is taken at its middle: up to half of it is left "
            "in each view's pose; mmv capture records the approach"]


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
    scene: SceneOptions | None = None,
    pixels: Sequence[tuple[float, float]] = (),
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
    scene : SceneOptions, optional
        Also measure what each measure group's views show (:mod:`mmv.scene`); its views then
        need not show the board.
    pixels : (u, v) pixels of each measure group's first view to measure, and the
        distances between them (``--pixel``, :func:`mmv.scene.measure_pixels`).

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
    if scene is not None or pixels:
        # The scene's k-d trees (scipy.spatial, 0.9 s to import), loaded beside the board's
        # corner detection rather than after it.
        preload("scipy.spatial", "mmv.calibration.scene")
    setup = calibration.setup
    if setup != dataset.setup:
        raise InputError(f"{calibration.path}: setup: {setup!r}, but "
                         f"{dataset.root / 'dataset.json'} is {dataset.setup!r}")
    check_camera(dataset, calibration)
    fit = read_calibration_fit(calibration) if fit is None else fit
    warnings: list[str] = []
    if calibration.chain is not None:
        # Its X belongs to the calibrated head: the views' poses go through that head.
        dataset = with_chain(dataset, calibration.chain)
        warnings += chain_warnings(dataset, calibration.chain)
    if calibration.camera is None:  # made from board poses: the dataset's camera (checked)
        calibration = replace(calibration, camera=dataset.camera)
    seeing = scene is not None or bool(pixels)  # views that need not show the board
    if detector == "saddle" and dataset.board.type == "chessboard" and not seeing:
        observations = observe_predicted(dataset, calibration, timings, workers)
    else:
        # A scene's views need not show the board.
        observations = observe(dataset.measure, dataset, calibration.camera, timings, detector,
                               workers, board_required=not seeing)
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
    scenes: tuple[ScenePoints, ...] = ()
    if scene is not None:
        t0 = time.perf_counter()
        scenes = measure_scene(dataset, calibration, fit, scene, workers)
        timings.add("scene points", time.perf_counter() - t0)
    rulers: tuple[Ruler, ...] = ()
    if pixels:
        t0 = time.perf_counter()
        options = scene or SceneOptions()
        rulers = tuple(measure_pixels(i, g, dataset, calibration, fit, pixels, options,
                                      scenes[i].feature_sigma_px if scenes else None)
                       for i, g in enumerate(dataset.measure))
        timings.add("marked pixels", time.perf_counter() - t0)
    timings.add("total", time.perf_counter() - t_start)
    return MeasureRun(tuple(results), calibration, dataset.board, timings,
                      dataset.measure_frame, order_from, tuple(warnings), scenes, rulers)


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
