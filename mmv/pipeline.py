"""The pipeline's steps: from a dataset to its camera, observed stations and groups.

:class:`mmv.session.Session` runs them once and solves on their output. Detection results
are recorded on the station (a board not found is a result); only bad input raises. Timings
are kept so the summary can say where the time went.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.board_pose import (
    BoardPose,
    board_pose_from_corners,
    board_pose_in_other_order,
)
from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel
from mmv.calibration.consistency import diagnose_motions
from mmv.calibration.corners import (
    DEFAULT_DETECTOR,
    CornerDetection,
    detect_corners,
    detect_predicted,
    glimpse_chessboard,
    not_found,
)
from mmv.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from mmv.calibration.orientation import choose_orientations
from mmv.calibration.results import GroupPoses
from mmv.calibration.stations import CornerStation, JointPrior
from mmv.errors import InputError
from mmv.formats.dataset import Dataset, Station, read_image

if TYPE_CHECKING:
    # The refinement is a large import: imported by the steps that use it, so
    # that detection alone (mmv measure) does without.
    from mmv.calibration.stations import CornerStation, JointPrior

Array = NDArray[np.float64]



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
    # Every T_cam_board its corner orders allow (one unless the board is symmetric), kept
    # for a view the motions refused too: what the motion check needs (motion_findings).
    candidates: tuple[Array, ...] = ()


@dataclass
class Timings:
    """Seconds spent per step, in the order they ran."""

    steps: dict[str, float] = field(default_factory=dict)

    def add(self, step: str, seconds: float) -> None:
        """Add ``seconds`` to ``step``'s total."""
        self.steps[step] = self.steps.get(step, 0.0) + seconds


# Searching images for a board that is in none of them costs every search on every image:
# a chessboard declared 5x5 in images of a 6x6 one took 1.4 s an image (the sector-based
# search and the classic one without its fast check behind it), 22 s to refuse a session
# that calibrates in 1.2 s. So a quick look at the images comes first
# (corners.glimpse_chessboard); where it sees the board in none, the full searches try the
# first FULL_SEARCH_PROBES images, and the others only when one of those finds it.
FULL_SEARCH_PROBES = 2


def _detect_all(images: list[tuple[Station, NDArray[np.uint8]]], board: Board,
                detector: str, workers: int,
                predicted: Mapping[int, Array] | None = None) -> list[CornerDetection]:
    """Corner detection of many images on ``workers`` threads (OpenCV releases the GIL).

    A station in ``predicted`` (keyed by ``id(station)``) has its corners refined from the
    prediction (:func:`mmv.calibration.corners.detect_predicted`), and searched for only
    when that fails its checks; what the refinement said is kept in ``rejected``. A board
    that a quick look sees in no image is searched for in full in the first
    :data:`FULL_SEARCH_PROBES` images only, unless one of those has it.
    """
    def one(item):
        station, image = item
        guess = None if predicted is None else predicted.get(id(station))
        if guess is not None:
            d = detect_predicted(image, board, guess)
            if d.found:
                return d
            searched = detect_corners(image, board, detector)
            return replace(searched, rejected=(f"predicted: {d.reason}",) + searched.rejected)
        return detect_corners(image, board, detector)

    if len(images) <= FULL_SEARCH_PROBES or glimpse_chessboard(images[0][1], board) or \
            any(_run(lambda item: glimpse_chessboard(item[1], board), images[1:], workers)):
        return _run(one, images, workers)
    probes = _run(one, images[:FULL_SEARCH_PROBES], workers)
    if any(d.found for d in probes):
        return probes + _run(one, images[FULL_SEARCH_PROBES:], workers)
    c, r = board.inner_corners
    skipped = not_found(f"board of {c}x{r} inner corners not found: a quick look saw it in "
                        f"none of the {len(images)} images, and the full searches not in the "
                        f"first {FULL_SEARCH_PROBES}")
    return probes + [skipped] * (len(images) - FULL_SEARCH_PROBES)


T = TypeVar("T")
R = TypeVar("R")


def _run(fn: Callable[[T], R], items: Sequence[T], workers: int) -> list[R]:
    """``[fn(i) for i in items]`` on ``workers`` threads (for work in OpenCV, which releases
    the GIL); the first exception in ``items``' order is the one raised."""
    if workers <= 1 or len(items) < 2:
        return [fn(i) for i in items]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fn, items))


def _station_image(station: Station, images: Mapping[Path, NDArray[np.uint8]] | None,
                   size: tuple[int, int] | None = None) -> NDArray[np.uint8]:
    """A station's image: from ``images`` when given (a session made in memory,
    :mod:`mmv.sim.synthetic`), else read from its file (its header checked against ``size``
    before it is decoded)."""
    assert station.image is not None  # only stations with an image are read
    if images is not None:
        return images[station.image]
    return read_image(station.image, station.where, size)


def resolve_camera(dataset: Dataset, timings: Timings, detector: str = DEFAULT_DETECTOR,
                   workers: int = 2, images: Mapping[Path, NDArray[np.uint8]] | None = None
                   ) -> tuple[CameraModel | None, IntrinsicsResult | None]:
    """The dataset's camera, or one calibrated from its ``intrinsics_images``; None for a
    dataset of board poses that names no camera. ``images``: as :func:`observe`'s."""
    if dataset.camera is not None or not dataset.intrinsics_images:
        return dataset.camera, None
    t0 = time.perf_counter()
    loaded = []
    for i, path in enumerate(dataset.intrinsics_images):
        station = Station(f"intrinsics_images[{i}]", 0, 0, None, path, None)
        loaded.append((station, _station_image(station, images)))
    sizes = {im.shape[::-1] for _, im in loaded}
    if len(sizes) != 1:
        raise InputError(f"{dataset.root}: intrinsics_images differ in size: {sorted(sizes)}")
    t1 = time.perf_counter()
    timings.add("read images", t1 - t0)
    found = [d for d in _detect_all(loaded, dataset.board, detector, workers) if d.found]
    t2 = time.perf_counter()
    timings.add("corner detection", t2 - t1)
    if not found:
        raise InputError(board_not_found(dataset, len(loaded)))
    # Any of a symmetric board's orders will do here: each view has its own board pose.
    result = calibrate_intrinsics([d.q_px for d in found],
                                  [dataset.board.corners_mm(d.ids) for d in found], sizes.pop())
    timings.add("intrinsics", time.perf_counter() - t2)
    return result.camera, result


def board_not_found(dataset: Dataset, n_images: int) -> str:
    """Why a dataset whose board is in none of its ``n_images`` images is bad input."""
    b = dataset.board
    if b.type == "charuco":
        return (f"{dataset.root / 'dataset.json'}: board: the {b.describe()} was not found in "
                f"any of {n_images} images; check squares, dictionary and marker size")
    c, r = b.inner_corners
    return (f"{dataset.root / 'dataset.json'}: board.inner_corners: a board of {c}x{r} inner "
            f"corners was not found in any of {n_images} images; check the board size "
            "(inner corners, not squares)")


def observe(groups: tuple[tuple[Station, ...], ...], dataset: Dataset, camera: CameraModel,
            timings: Timings, detector: str = DEFAULT_DETECTOR, workers: int = 2,
            images: Mapping[Path, NDArray[np.uint8]] | None = None, *,
            predicted: Mapping[int, Array] | None = None,
            board_required: bool = True) -> tuple[tuple[Observation, ...], ...]:
    """Read, detect and solve PnP for every station of ``groups``, and check each view.

    ``images`` maps a station's ``image`` path to its 8-bit image, for a session made in
    memory (:mod:`mmv.sim.synthetic`); None reads the files.

    A view is refused, with its reason on the observation, when its board is not found, when
    its PnP residual is far above the session's (:func:`pnp_rms_bound_px`), or when a
    symmetric board's order cannot be fixed from the motions
    (:func:`mmv.calibration.orientation.choose_orientations`). ``predicted`` maps
    ``id(station)`` to its corners (N, 2) px in id order, predicted from the motion: those are
    refined instead of searched (:func:`_detect_all`). A board found in no image at all is
    bad input (InputError) unless ``board_required`` is False.
    """
    t0 = time.perf_counter()
    stations = [s for g in groups for s in g if s.image is not None]

    def read(s: Station) -> tuple[Station, NDArray[np.uint8]]:
        image = _station_image(s, images, camera.image_size)
        if image.shape[::-1] != tuple(camera.image_size):
            raise InputError(
                f"{s.where}.image: {s.image} is {image.shape[1]}x{image.shape[0]} "
                f"but the camera is {camera.image_size[0]}x{camera.image_size[1]}"
            )
        return s, image

    # PNG decoding, like detection, runs in OpenCV without the GIL: on two threads it takes
    # half the time. The first bad image in dataset order is the one reported.
    to_detect = _run(read, stations, workers)
    t1 = time.perf_counter()
    timings.add("read images", t1 - t0)
    detections = dict(zip((id(s) for s, _ in to_detect),
                          _detect_all(to_detect, dataset.board, detector, workers, predicted)))
    t2 = time.perf_counter()
    timings.add("corner detection", t2 - t1)
    if board_required and to_detect and not any(d.found for d in detections.values()):
        raise InputError(board_not_found(dataset, len(to_detect)))

    views = [_View(s, detections.get(id(s)), dataset.view_pose(s)) for g in groups for s in g]
    # solvePnP also releases the GIL, and a symmetric board solves it per corner order.
    _run(lambda v: v.solve_pnp(dataset.board, camera), views, workers)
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
        self.kept: tuple[Array, ...] = ()  # candidates of a view the motions refused

    def solve_pnp(self, board: Board, camera: CameraModel) -> None:
        d = self.detection
        if d is None or not d.found:
            return
        first: tuple[Array, BoardPose] | None = None
        for ids in (d.ids,) + d.alternatives:
            p_board = board.corners_mm(ids)
            if first is None:
                pose = board_pose_from_corners(d.q_px, p_board, camera)
                first = (p_board, pose)
            else:  # a symmetric board's other order: the same PnP, turned
                pose = board_pose_in_other_order(first[1], first[0], p_board)
            self.orders.append(ids)
            self.board_points.append(p_board)
            self.poses.append(pose.T_cam_board)
            self.rms_px.append(pose.rms_px)

    def refuse(self, reason: str, keep_candidates: bool = False) -> None:
        """Not used, for ``reason``; ``keep_candidates``: its board poses stay for the motion
        check (a view refused by the motions, not one whose pose is bad)."""
        self.kept = tuple(self.poses) if keep_candidates else ()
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
            return Observation(s, self.T_view, s.board_pose, None, None,
                               candidates=(s.board_pose,))
        if not self.poses:
            return Observation(s, self.T_view, None, None, None, self.failure,
                               candidates=self.kept)
        ids = self.orders[self.chosen]
        order = np.argsort(ids)
        d = self.detection
        assert d is not None  # a pose was solved from it
        return Observation(s, self.T_view, self.poses[self.chosen], d.q_px[order],
                           self.rms_px[self.chosen], "", ids[order],
                           self.board_points[self.chosen][order], d.detector,
                           tuple(self.poses))


def _choose_orders(views: list[_View], dataset: Dataset) -> None:
    """Fix a symmetric board's corner order at every view from the motions, or refuse it."""
    live = [v for v in views if v.candidates]
    if not any(len(v.candidates) > 1 for v in live):
        return
    angle_tol, pitch_tol = motion_tolerances(
        dataset, [float(np.linalg.norm(T[:3, 3])) for v in live for T in v.candidates[:1]])
    choice = choose_orientations([v.T_view for v in live], [v.candidates for v in live],
                                 angle_tolerance_deg=angle_tol, pitch_tolerance_mm=pitch_tol)
    for v, k, reason in zip(live, choice.chosen, choice.reasons):
        if k is None:
            v.refuse(reason, keep_candidates=True)
        else:
            v.chosen = k


def motion_tolerances(dataset: Dataset, distances_mm: list[float]) -> tuple[float, float]:
    """How far a camera motion's angle (deg) and screw pitch (mm) may be from the end
    motion's, for a dataset whose boards are at ``distances_mm`` from the camera."""
    return (max(ORDER_ANGLE_FLOOR_DEG, ORDER_PRECISIONS * dataset.precision_deg),
            max(ORDER_PITCH_FLOOR_MM, ORDER_PITCH_SHARE * float(np.median(distances_mm))))


def motion_findings(observations: tuple[tuple[Observation, ...], ...],
                    dataset: Dataset) -> list[str]:
    """What the stations' motions say is wrong with the inputs (units, square size, focal
    length, transposed or inverted poses), one sentence each
    (:func:`mmv.calibration.consistency.diagnose_motions`); empty when they agree."""
    obs = [o for g in observations for o in g if o.candidates]
    if not obs:
        return []
    angle_tol, pitch_tol = motion_tolerances(
        dataset, [float(np.linalg.norm(o.candidates[0][:3, 3])) for o in obs])
    return diagnose_motions([o.T_base_end for o in obs], [o.candidates for o in obs],
                            angle_tol, pitch_tol,
                            inverted_readings=dataset.setup == "eye_to_hand")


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
    """One :class:`GroupPoses` per group; a group with a failed station has no camera poses
    as a group, and keeps those of its stations with the board found (``found``)."""
    out = []
    for gi, obs in enumerate(observations):
        failed = [(si, o) for si, o in enumerate(obs) if o.T_cam_board is None]
        failure = "; ".join(f"station {si}: {o.failure}" for si, o in failed)
        boards = tuple(o.T_cam_board for o in obs)
        out.append(GroupPoses(
            gi, tuple(o.T_base_end for o in obs),
            None if failed else boards,
            float(np.radians(precision_deg)), failure, boards if failed else (),
        ))
    return out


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
            # A dataset's own chain (platform.kinematics, not the ideal head): its pose as
            # an end pose; only the chain's fit (--kinematics) models its readings.
            pan_tilt = st.end_pose is None and setup == "eye_in_hand" and st.chain is None
            encoder = np.radians([st.pitch_deg or 0.0, st.yaw_deg or 0.0]) if pan_tilt else None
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
