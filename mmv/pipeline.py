"""The pipeline steps: from a dataset folder to observed stations, to a hand-eye result.

Detection results are recorded on the station (a board not found is a result); only bad input
raises. Timings are kept so the summary can say where the time went.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.board_pose import board_pose_from_corners
from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.corners import CornerDetection, detect_corners
from mmv.calibration.crossval import (
    CrossValidation,
    LeaveOneOut,
    cross_validate,
    leave_one_station_out,
)
from mmv.calibration.handeye import (
    PAPER_METHODS,
    GroupPoses,
    HandEyeResult,
    screen_group,
    solve_paper,
)
from mmv.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from mmv.calibration.opencv_handeye import OPENCV_METHODS, solve_opencv
from mmv.calibration.orientation import choose_orientations
from mmv.calibration.refine import (
    CornerStation,
    JointPrior,
    RefineResult,
    board_from,
    refine_hand_eye,
)
from mmv.dataset import Dataset, Station, read_image
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

METHODS = PAPER_METHODS + tuple(OPENCV_METHODS) + ("refine",)
# The default method on datasets of board poses (no corners for refine).
POSE_FALLBACK = "park"


@dataclass(frozen=True)
class Observation:
    """What one station gave: the end pose, and the board pose when the board was found.

    q_px : (M, 2) detected corners in id order, None for board_pose stations or failures.
    ids : (M,) their board corner ids (docs/formats.md, "Boards"), None with ``q_px``.
    failure : why the view is not used ("" when it is); a refused view has neither ``q_px``
        nor ``T_cam_board``.
    """

    station: Station
    T_base_end: Array
    T_cam_board: Array | None
    q_px: Array | None
    pnp_rms_px: float | None
    failure: str = ""
    ids: NDArray[np.int64] | None = None
    p_board_mm: Array | None = None  # (M, 3) board points of ids, mm
    detector: str = ""  # which search found the corners (corners.CornerDetection.detector)


@dataclass
class Timings:
    """Seconds spent per step, in the order they ran."""

    steps: dict[str, float] = field(default_factory=dict)

    def add(self, step: str, seconds: float) -> None:
        self.steps[step] = self.steps.get(step, 0.0) + seconds


@dataclass(frozen=True)
class CalibrationRun:
    """Everything ``mmv calibrate`` produced."""

    result: HandEyeResult
    camera: CameraModel
    intrinsics: IntrinsicsResult | None
    observations: tuple[tuple[Observation, ...], ...]
    timings: Timings
    refinement: RefineResult | None = None  # method refine: covariance, residuals, rejections
    cross_validation: CrossValidation | None = None
    leave_one_out: LeaveOneOut | None = None
    notes: tuple[str, ...] = ()  # what the run did other than asked, first in the summary


def _detect_all(images: list[tuple[Station, NDArray[np.uint8]]], board: Board,
                detector: str, workers: int) -> list[CornerDetection]:
    """Corner detection of many images on ``workers`` threads (OpenCV releases the GIL)."""
    def one(item):
        return detect_corners(item[1], board, detector)

    if workers <= 1 or len(images) < 2:
        return [one(i) for i in images]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, images))


def resolve_camera(dataset: Dataset, timings: Timings, detector: str = "sb",
                   workers: int = 2) -> tuple[CameraModel | None, IntrinsicsResult | None]:
    """The dataset's camera, or one calibrated from its ``intrinsics_images``; None for a
    dataset of board poses that names no camera."""
    if dataset.camera is not None or not dataset.intrinsics_images:
        return dataset.camera, None
    t0 = time.perf_counter()
    loaded = []
    for i, path in enumerate(dataset.intrinsics_images):
        loaded.append((Station(f"intrinsics_images[{i}]", 0, 0, None, path, None),
                       read_image(path, f"intrinsics_images[{i}]")))
    sizes = {im.shape[::-1] for _, im in loaded}
    if len(sizes) != 1:
        raise InputError(f"{dataset.root}: intrinsics_images differ in size: {sorted(sizes)}")
    t1 = time.perf_counter()
    timings.add("read images", t1 - t0)
    found = [d for d in _detect_all(loaded, dataset.board, detector, workers) if d.found]
    t2 = time.perf_counter()
    timings.add("corner detection", t2 - t1)
    if not found:
        raise InputError(_board_not_found(dataset, len(loaded)))
    # Any of a symmetric board's orders will do here: each view has its own board pose.
    result = calibrate_intrinsics([d.q_px for d in found],
                                  [dataset.board.corners_mm(d.ids) for d in found], sizes.pop())
    timings.add("intrinsics", time.perf_counter() - t2)
    return result.camera, result


def _board_not_found(dataset: Dataset, n_images: int) -> str:
    b = dataset.board
    if b.type == "charuco":
        return (f"{dataset.root / 'dataset.json'}: board: the {b.describe()} was not found in "
                f"any of {n_images} images; check squares, dictionary and marker size")
    c, r = b.inner_corners
    return (f"{dataset.root / 'dataset.json'}: board.inner_corners: a board of {c}x{r} inner "
            f"corners was not found in any of {n_images} images; check the board size "
            "(inner corners, not squares)")


def observe(groups: tuple[tuple[Station, ...], ...], dataset: Dataset, camera: CameraModel,
            timings: Timings, detector: str = "sb",
            workers: int = 2) -> tuple[tuple[Observation, ...], ...]:
    """Read, detect and solve PnP for every station of ``groups``, and check each view.

    A view is refused, with its reason on the observation, when its board is not found, when
    its PnP residual is far above the session's (:func:`pnp_rms_bound_px`), or when a
    symmetric board's order cannot be fixed from the motions
    (:func:`mmv.calibration.orientation.choose_orientations`).
    """
    t0 = time.perf_counter()
    to_detect: list[tuple[Station, NDArray[np.uint8]]] = []
    for g in groups:
        for s in g:
            if s.image is not None:
                image = read_image(s.image, s.where)
                if image.shape[::-1] != tuple(camera.image_size):
                    raise InputError(
                        f"{s.where}.image: {s.image} is {image.shape[1]}x{image.shape[0]} "
                        f"but the camera is {camera.image_size[0]}x{camera.image_size[1]}"
                    )
                to_detect.append((s, image))
    t1 = time.perf_counter()
    timings.add("read images", t1 - t0)
    detections = dict(zip((id(s) for s, _ in to_detect),
                          _detect_all(to_detect, dataset.board, detector, workers)))
    t2 = time.perf_counter()
    timings.add("corner detection", t2 - t1)
    if to_detect and not any(d.found for d in detections.values()):
        raise InputError(_board_not_found(dataset, len(to_detect)))

    views = [_View(s, detections.get(id(s)), dataset.view_pose(s)) for g in groups for s in g]
    for v in views:
        v.solve_pnp(dataset.board, camera)
    bound = pnp_rms_bound_px([v.rms_px[0] for v in views if v.rms_px])
    for v in views:
        if v.rms_px and v.rms_px[0] > bound:
            v.refuse(f"PnP residual {v.rms_px[0]:.2f} px RMS is above {bound:.2f} px, "
                     f"{PNP_RMS_FACTOR:g}x the session's median: the corners do not fit "
                     "the board (a wrong grid, blur or a moved board)")
    _choose_orders(views, dataset)
    it = iter(views)
    out = tuple(tuple(next(it).observation() for _ in g) for g in groups)
    timings.add("board pose (PnP)", time.perf_counter() - t2)
    return out


# A view whose PnP residual exceeds this many times the session's median is refused, and
# never for a residual below the floor (sharp simulated images have medians of 0.02 px).
PNP_RMS_FACTOR = 5.0
PNP_RMS_FLOOR_PX = 0.5


def pnp_rms_bound_px(rms_px: list[float]) -> float:
    """The largest PnP RMS residual a view of this session may have, px."""
    if not rms_px:
        return float("inf")
    return max(PNP_RMS_FLOOR_PX, PNP_RMS_FACTOR * float(np.median(rms_px)))


class _View:
    """One station while its observation is being built: detection, PnP per corner order."""

    def __init__(self, station: Station, detection: CornerDetection | None, T_view: Array):
        self.station = station
        self.T_view = T_view  # Dataset.view_pose: T_base_end, or T_end_base eye-to-hand
        self.detection = detection
        self.failure = "" if detection is None or detection.found else detection.reason
        self.orders: list[NDArray[np.int64]] = []  # ids per allowed corner order
        self.board_points: list[Array] = []
        self.poses: list[Array] = []
        self.rms_px: list[float] = []
        self.chosen = 0

    def solve_pnp(self, board: Board, camera: CameraModel) -> None:
        d = self.detection
        if d is None or not d.found:
            return
        for ids in (d.ids,) + d.alternatives:
            p_board = board.corners_mm(ids)
            pose = board_pose_from_corners(d.q_px, p_board, camera)
            self.orders.append(ids)
            self.board_points.append(p_board)
            self.poses.append(pose.T_cam_board)
            self.rms_px.append(pose.rms_px)

    def refuse(self, reason: str) -> None:
        self.failure = reason
        self.orders, self.board_points, self.poses, self.rms_px = [], [], [], []

    @property
    def candidates(self) -> list[Array]:
        if self.station.board_pose is not None:
            return [self.station.board_pose]
        return self.poses

    def observation(self) -> Observation:
        s = self.station
        if s.board_pose is not None:
            return Observation(s, self.T_view, s.board_pose, None, None)
        if not self.poses:
            return Observation(s, self.T_view, None, None, None, self.failure)
        ids = self.orders[self.chosen]
        order = np.argsort(ids)
        d = self.detection
        return Observation(s, self.T_view, self.poses[self.chosen], d.q_px[order],
                           self.rms_px[self.chosen], "", ids[order],
                           self.board_points[self.chosen][order], d.detector)


def _choose_orders(views: list[_View], dataset: Dataset) -> None:
    """Fix a symmetric board's corner order at every view from the motions, or refuse it."""
    live = [v for v in views if v.candidates]
    if not any(len(v.candidates) > 1 for v in live):
        return
    distances = [np.linalg.norm(T[:3, 3]) for v in live for T in v.candidates[:1]]
    choice = choose_orientations(
        [v.T_view for v in live], [v.candidates for v in live],
        angle_tolerance_deg=max(ORDER_ANGLE_FLOOR_DEG, ORDER_PRECISIONS * dataset.precision_deg),
        pitch_tolerance_mm=max(ORDER_PITCH_FLOOR_MM, ORDER_PITCH_SHARE * np.median(distances)))
    for v, k, reason in zip(live, choice.chosen, choice.reasons):
        if k is None:
            v.refuse(reason)
        else:
            v.chosen = k


# How far a motion's camera angle may be from its end angle when a symmetric board's order
# is chosen: this many times the screening's delta, and at least the floor (the camera's own
# angle noise); the screw pitch likewise, as a share of the board's distance.
ORDER_PRECISIONS = 6.0
ORDER_ANGLE_FLOOR_DEG = 0.5
ORDER_PITCH_SHARE = 0.01
ORDER_PITCH_FLOOR_MM = 2.0


@dataclass(frozen=True)
class RejectedView:
    """A view the run did not use, and why (docs/formats.md lets calibration.json carry these)."""

    where: str  # "groups[2].stations[1]"
    image: str | None
    reason: str


def rejected_views(observations: tuple[tuple[Observation, ...], ...]) -> list[RejectedView]:
    """Every station whose view is not used, in dataset order."""
    return [RejectedView(o.station.where, None if o.station.image is None else
                         o.station.image.name, o.failure)
            for obs in observations for o in obs if o.failure]


def group_poses(observations: tuple[tuple[Observation, ...], ...],
                precision_deg: float) -> list[GroupPoses]:
    """One :class:`GroupPoses` per group; a group with a failed station has no camera poses."""
    out = []
    for gi, obs in enumerate(observations):
        failed = [(si, o) for si, o in enumerate(obs) if o.T_cam_board is None]
        failure = "; ".join(f"station {si}: {o.failure}" for si, o in failed)
        out.append(GroupPoses(
            gi, tuple(o.T_base_end for o in obs),
            None if failed else tuple(o.T_cam_board for o in obs),
            float(np.radians(precision_deg)), failure,
        ))
    return out


def solve(groups: list[GroupPoses], method: str, group: int | None = None) -> HandEyeResult:
    """Any of the product's pose-based methods on the same groups (refine: solve_refine)."""
    if method == "refine":
        raise InputError("refine works on the corners, not the poses: use solve_refine")
    if method in PAPER_METHODS:
        return solve_paper(groups, method, group)
    if method not in OPENCV_METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    usable = [g for g in groups if g.usable]
    if not usable:
        raise GeometryError(f"{method} needs at least one group with the board found in all "
                            "its stations, got none")
    T_be = [T for g in usable for T in g.T_base_end]
    T_cb = [T for g in usable for T in g.T_cam_board]
    X = solve_opencv(T_be, T_cb, method)
    return HandEyeResult(method, X, tuple(g.index for g in usable),
                         tuple(screen_group(g) for g in groups))


def corner_stations(observations: tuple[tuple[Observation, ...], ...],
                    setup: str = "eye_in_hand") -> list[CornerStation]:
    """The stations with detected corners, as the refinement takes them (``setup`` as the
    dataset's: eye-to-hand stations are end poses, inverted, :meth:`Dataset.view_pose`)."""
    out = []
    for gi, obs in enumerate(observations):
        for si, o in enumerate(obs):
            if o.q_px is None:
                continue
            st = o.station
            # Eye-to-hand, the view pose is T_end_base: a 6-DOF reading (even of a pan/tilt
            # unit's encoders, which its inverse no longer follows as two angles).
            pan_tilt = st.end_pose is None and setup == "eye_in_hand"
            encoder = np.radians([st.pitch_deg, st.yaw_deg]) if pan_tilt else None
            out.append(CornerStation(gi, si, o.q_px, o.p_board_mm, encoder,
                                     None if pan_tilt else o.T_base_end, o.T_cam_board,
                                     inverted_reading=setup == "eye_to_hand"))
    return out


def joint_prior(dataset: Dataset) -> JointPrior:
    """The refinement's prior from the dataset's ``platform`` (docs/formats.md; the optional
    ``motion_precision_deg`` and ``translation_precision_mm`` default to 0 and 0.1 mm).
    """
    platform = dataset.raw.get("platform") or {}
    extra = {k: float(platform[k]) for k in ("motion_precision_deg", "translation_precision_mm")
             if isinstance(platform.get(k), (int, float)) and not isinstance(platform[k], bool)}
    return JointPrior.from_platform(dataset.encoder_resolution_deg,
                                    rotation_precision_deg=dataset.rotation_precision_deg,
                                    **extra)


def solve_refine(observations: tuple[tuple[Observation, ...], ...], groups: list[GroupPoses],
                 camera: CameraModel, dataset: Dataset) -> tuple[HandEyeResult, RefineResult]:
    """The joint refinement on every detected corner; also as a HandEyeResult whose verdicts
    are the paper's screening (for the summary's table).
    """
    stations = corner_stations(observations, dataset.setup)
    if not stations:
        raise GeometryError("refine (the default method) needs detected corners, and this "
                            "dataset gives board poses only; choose a pose-based method: "
                            "--method park (the most accurate of them), bm or lm")
    ref = refine_hand_eye(stations, camera, joint_prior(dataset))
    return HandEyeResult("refine", ref.X, ref.used_groups,
                         tuple(screen_group(g) for g in groups)), ref


def station_solver(method: str, camera: CameraModel, dataset: Dataset,
                   group: int | None = None):
    """``method`` as a function of the stations it may use: (CornerStation list) -> (X,
    ``T_base_board``), for :func:`mmv.calibration.crossval.leave_one_station_out`.

    Pose-based methods take each group's remaining stations as a group when at least three
    remain (their motions run between consecutive stations, docs/formats.md), and the board pose
    as the mean of ``T_base_end @ X @ T_cam_board`` over the same stations.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    prior = joint_prior(dataset)

    def solve_stations(train: list[CornerStation]) -> tuple[Array, Array]:
        if method == "refine":
            result = refine_hand_eye(train, camera, prior)
            return result.X, result.T_base_board
        by_group: dict[int, list[CornerStation]] = {}
        for s in train:
            by_group.setdefault(s.group, []).append(s)
        groups = [GroupPoses(g, tuple(s.T_base_end for s in members),
                             tuple(s.T_cam_board for s in members),
                             float(np.radians(dataset.precision_deg)))
                  for g, members in sorted(by_group.items()) if len(members) >= 3]
        X = solve(groups, method, group).X
        return X, board_from(train, X)

    return solve_stations


def calibrate_dataset(dataset: Dataset, method: str = "refine", group: int | None = None,
                      detector: str = "sb", workers: int = 2,
                      cross_validate_k: int | None = None,
                      leave_one_out: bool = False) -> CalibrationRun:
    """The whole of ``mmv calibrate``: camera, observations, screening and the solver.

    With ``cross_validate_k`` (refine only) also a K-fold cross-validation over the groups;
    on a dataset of end-pose stations (a robot arm, often one group) it also gives, and where
    the groups are too few for K folds only gives, the leave-one-station-out prediction.
    ``leave_one_out`` asks for that prediction with any method.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if cross_validate_k is not None and method != "refine":
        raise InputError(f"--cross-validate needs --method refine, got --method {method}")
    if not dataset.groups:
        raise GeometryError(f"{dataset.root / 'dataset.json'}: groups: the dataset has no "
                            "calibration groups")
    timings = Timings()
    t_start = time.perf_counter()
    camera, intrinsics = resolve_camera(dataset, timings, detector, workers)
    observations = observe(dataset.groups, dataset, camera, timings, detector, workers)
    t0 = time.perf_counter()
    groups = group_poses(observations, dataset.precision_deg)
    refinement = crossval = loo = None
    notes = []
    if method == "refine" and not corner_stations(observations, dataset.setup):
        # refine works on the corners; poses detected elsewhere carry none.
        notes.append(f"refine needs detected corners and this dataset gives board poses "
                     f"only, so X is by {POSE_FALLBACK} (the most accurate pose-based method)")
        if cross_validate_k is not None:
            raise InputError("--cross-validate needs detected corners (refine), and this "
                             "dataset gives board poses only")
        method = POSE_FALLBACK
    if method == "refine":
        result, refinement = solve_refine(observations, groups, camera, dataset)
    else:
        result = solve(groups, method, group)
    timings.add("screening and solve", time.perf_counter() - t0)
    arm = any(s.end_pose is not None for g in dataset.groups for s in g)
    if cross_validate_k is not None:
        t1 = time.perf_counter()
        if not arm or cross_validate_k <= len(refinement.used_groups):
            crossval = cross_validate(corner_stations(observations, dataset.setup), camera,
                                      joint_prior(dataset), cross_validate_k, refinement)
        timings.add("cross-validation", time.perf_counter() - t1)
    if leave_one_out or (cross_validate_k is not None and arm):
        t1 = time.perf_counter()
        loo = leave_one_station_out(corner_stations(observations, dataset.setup), camera,
                                    station_solver(method, camera, dataset, group))
        timings.add("leave-one-out", time.perf_counter() - t1)
    timings.add("total", time.perf_counter() - t_start)
    return CalibrationRun(result, camera, intrinsics, observations, timings, refinement,
                          crossval, loo, tuple(notes))
