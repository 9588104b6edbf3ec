"""A Session: one dataset, its camera and its observations, and the one method dispatcher.

The corners are detected once, when the session is opened; every method, the leave-one-out
prediction and the cross-validation then work on the same observations. Every caller (the
CLI, the report, the studies, the benchmarks) solves through :meth:`Session.solve` or, for
board poses made elsewhere, :func:`mmv.calibration.solve.solve_poses`; the method names are
the registry's (:mod:`mmv.calibration.methods`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.board_check import board_warnings
from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import check_corner_noise, check_result_plausible
from mmv.calibration.consistency import (
    diagnose_pan_tilt_hand_eye,
    disagreement,
    joint_misfit_finding,
)
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.geometry import mean_pose, rotation_error_rad
from mmv.calibration.handeye import (
    RobotScreening,
    robot_screening,
    screen_group,
)
from mmv.calibration.intrinsics import IntrinsicsResult
from mmv.calibration.kinematics import (
    IDEAL_HEAD,
    ChainFit,
    HeadChoice,
    HeadPrediction,
    PoseStation,
    choose_chain,
    prediction_floor_px,
    prediction_rms_px,
)
from mmv.calibration.methods import POSE_FALLBACK
from mmv.calibration.methods import method as registered
from mmv.calibration.results import GroupPoses, HandEyeResult
from mmv.calibration.solve import solve_poses
from mmv.errors import GeometryError, InputError, MmvError, ModelMisfitError
from mmv.formats.dataset import Dataset, load_dataset
from mmv.pipeline import (
    Observation,
    Timings,
    corner_stations,
    group_poses,
    joint_prior,
    motion_findings,
    observe,
    resolve_camera,
)

if TYPE_CHECKING:
    from mmv.calibration.crossval import CrossValidation, LeaveOneOut
    from mmv.calibration.results import RefineResult
    from mmv.calibration.stations import CornerStation, JointPrior

Array = NDArray[np.float64]
# (training stations) -> (X, T_base_board): a method as leave-one-out calls it.
StationSolver = Callable[[list["CornerStation"]], tuple[Array, Array]]


def preload(*modules: str) -> None:
    """Start importing ``modules``, in turn, on a background thread, beside corner detection.

    OpenCV's detection runs without the GIL, so an import (the refinement's modules, and for
    robot stations scipy.optimize, 0.3-0.6 s) can go on beside it; the thread that needs the
    module later waits for the import to finish (Python's module lock), or finds it done. An
    import that fails here fails again, with its traceback, where the module is used.
    """
    def run() -> None:
        for module in modules:
            try:
                import_module(module)
            except Exception:  # raised again, with its traceback, where the module is used
                pass

    threading.Thread(target=run, name="preload", daemon=True).start()


# A robot's noise figures (platform.rotation_precision_deg, translation_precision_mm) are the
# centres of the refinement's weak hyperprior; on few stations the likelihood cannot split
# rotation from translation noise and the figures decide where the levels end, and with
# them X. X is solved again with both figures this factor smaller and larger; a move beyond
# X's own 1-sigma is said, with how to give the robot's real figures.
PRIOR_SENSITIVITY_FACTOR = 5.0
# The chain's fit (a dataset's own chain, which refine does not judge) drops a station whose
# residuals are this unlikely under its noise, and solves again on at least this many.
CHAIN_REJECT_P = 1e-4
MIN_CHAIN_STATIONS = 6


@dataclass(frozen=True)
class PriorSensitivity:
    """How far X moves when a robot's noise figures are PRIOR_SENSITIVITY_FACTOR smaller
    and larger (refine on end-pose stations).

    Attributes
    ----------
    factor : the factor.
    rotation_deg, translation_mm : X's move (rotation angle, translation norm) with the
        figures divided and multiplied by the factor.
    sigma_rotation_deg, sigma_translation_mm : X's largest 1-sigma per axis.
    failure : why a re-solve failed ("" when both ran).
    """

    factor: float
    rotation_deg: tuple[float, float]
    translation_mm: tuple[float, float]
    sigma_rotation_deg: float
    sigma_translation_mm: float
    failure: str = ""

    @property
    def decisive(self) -> bool:
        """Whether the figures move X by more than its 1-sigma."""
        return (max(self.rotation_deg) > self.sigma_rotation_deg
                or max(self.translation_mm) > self.sigma_translation_mm)


@dataclass
class Session:
    """A dataset with its camera and observations, ready for any method.

    Attributes
    ----------
    dataset : the dataset as read (docs/formats.md).
    camera : its intrinsics (given, or calibrated from ``intrinsics_images``); None for a
        dataset of board poses that names none.
    intrinsics : the intrinsics calibration, when the session made one.
    observations : per group, per station, what the view gave.
    timings : seconds per step, from opening on.
    """

    dataset: Dataset
    camera: CameraModel | None
    intrinsics: IntrinsicsResult | None
    observations: tuple[tuple[Observation, ...], ...]
    timings: Timings = field(default_factory=Timings)

    @classmethod
    def open(cls, dataset: Dataset | Path | str, detector: str = DEFAULT_DETECTOR, workers: int = 2,
             images: Mapping[Path, NDArray[np.uint8]] | None = None) -> Session:
        """Read a dataset (or take one read already), resolve its camera, detect its corners.

        Parameters
        ----------
        dataset : a :class:`Dataset` or the folder of its ``dataset.json``.
        detector : the corner search, ``"saddle"`` (the default), ``"sb"`` or ``"classic"``
            (:func:`mmv.calibration.corners.detect_corners`).
        workers : threads for the detection.
        images : the images by their stations' ``image`` paths, for a dataset made in memory
            (:meth:`mmv.sim.synthetic.SyntheticSession.session`); None reads the files.
        """
        if not isinstance(dataset, Dataset):
            dataset = load_dataset(Path(dataset))
        # Robot stations estimate their noise levels with scipy.optimize; pan/tilt ones do not.
        robot = any(s.end_pose is not None for g in dataset.groups for s in g)
        preload("mmv.calibration.refine", *(["scipy.optimize"] if robot else []))
        timings = Timings()
        camera, intrinsics = resolve_camera(dataset, timings, detector, workers, images)
        observations = observe(dataset.groups, dataset, camera, timings, detector, workers,
                               images)
        return cls(dataset, camera, intrinsics, observations, timings)

    @cached_property
    def screening(self) -> RobotScreening | None:
        """A robot's screening delta, from its declared precision and its motions' spread
        (:func:`~mmv.calibration.handeye.robot_screening`); None for encoder angles, whose
        resolution is the paper's delta as it stands."""
        if not self.end_poses:
            return None
        return robot_screening(group_poses(self.observations, self.dataset.precision_deg),
                               float(np.radians(self.dataset.precision_deg)))

    @cached_property
    def groups(self) -> list[GroupPoses]:
        """One :class:`GroupPoses` per group of the dataset, at the screening's delta
        (infinite: not screened)."""
        groups = group_poses(self.observations, self.dataset.precision_deg)
        if self.screening is None:
            return groups
        delta = self.screening.delta_rad
        return [replace(g, precision_rad=np.inf if delta is None else delta) for g in groups]

    @cached_property
    def stations(self) -> list[CornerStation]:
        """Every station with detected corners, as the refinement takes them."""
        return corner_stations(self.observations, self.dataset.setup)

    @cached_property
    def prior(self) -> JointPrior:
        """The refinement's prior from the dataset's ``platform``."""
        return joint_prior(self.dataset)

    @property
    def end_poses(self) -> bool:
        """Whether any station is an end pose (a robot arm) rather than encoder angles."""
        return any(s.end_pose is not None for g in self.dataset.groups for s in g)

    def board_warnings(self) -> list[str]:
        """The board-size check (:mod:`mmv.calibration.board_check`) over the station images:
        found in too few, or at implausible PnP distances."""
        views = [o for group in self.observations for o in group if o.station.image is not None]
        # A view the motions refused still shows the board (its candidates): the board check
        # is about finding it, and the motion check says what the refusal means.
        distances = [float(np.linalg.norm(o.T_cam_board[:3, 3])) if o.T_cam_board is not None
                     else float(np.linalg.norm(o.candidates[0][:3, 3]))
                     for o in views if o.T_cam_board is not None or o.candidates]
        return board_warnings(self.dataset.board, len(views), distances)

    def default_method(self, method: str) -> tuple[str, str | None]:
        """The method that will run for ``method`` here, and why it differs (None: it does
        not): a method that needs corners falls back to :data:`POSE_FALLBACK` on board poses.
        """
        if registered(method).needs_corners and not self.stations:
            return POSE_FALLBACK, (f"{method} needs detected corners and this dataset gives "
                                   f"board poses only, so X is by {POSE_FALLBACK} (the most "
                                   "accurate pose-based method)")
        return method, None

    def solve(self, method: str, group: int | None = None,
              keep_all: bool = False) -> HandEyeResult:
        """X by ``method`` (a registry name) on this session's observations.

        The refinement's result carries X's covariance and the whole
        :class:`~mmv.calibration.results.RefineResult` (``refinement``); its verdicts are the
        paper's screening of the same groups, for the summary's table. ``keep_all`` solves
        the refinement without dropping stations or judging its residuals: the start of a
        fit with a richer model of the head (:meth:`choose_head`), not a result.
        """
        if not registered(method).needs_corners:
            return solve_poses(self.groups, method, group)
        if self.dataset.chain is not None and any(
                st.end_pose is None for g in self.dataset.groups for st in g):
            raise InputError(f"{method} models the ideal pan/tilt head's two readings, and "
                             "platform.kinematics describes another chain: mmv calibrate "
                             "--kinematics fits X through it")
        if not self.stations:
            raise GeometryError(f"{method} needs detected corners, and this dataset gives "
                                "board poses only; choose a pose-based method: park (the "
                                "most accurate of them), bm or lm")
        from mmv.calibration.refine import refine_hand_eye

        ref = refine_hand_eye(self.stations, self.camera, self.prior, reject=not keep_all)
        if not keep_all:
            self._check_refinement(ref)
        return HandEyeResult(method, ref.X, ref.used_groups,
                             tuple(screen_group(g) for g in self.groups),
                             covariance=ref.covariance, refinement=ref)

    def choose_head(self, ref: RefineResult | None, start: HandEyeResult | None = None
                    ) -> HeadChoice:
        """The nominal chain (the ideal head, or the dataset's ``platform.kinematics``)
        against the chain with its own parameters, fitted with X
        (:func:`mmv.calibration.kinematics.choose_chain`); backlash where every station
        records its ``approach``. On the ideal head, from refine's solution ``ref`` and on
        the stations it used; on another chain, which refine does not model, or on board
        poses alone, from the pose-based ``start`` and on every station with corners (or
        with its board pose)."""
        # The declared chain (with its datasheet's tolerances, the ideal head's too).
        nominal = self.dataset.declared or IDEAL_HEAD
        stations: list[CornerStation] | list[PoseStation]
        if ref is not None:
            used = {(f.group, f.station) for f in ref.stations}
            stations = [s for s in self.stations if (s.group, s.station) in used]
            X0, B0, sigma = ref.X, ref.T_base_board, ref.corner_sigma_px
        else:
            if start is None:
                raise InputError("the chain's fit needs a start: refine's or a pose method's")
            X0 = start.X
            if self.stations:
                stations = list(self.stations)
                pnp = [o.pnp_rms_px for g in self.observations for o in g
                       if o.pnp_rms_px is not None and np.isfinite(o.pnp_rms_px)]
                sigma = float(np.median(pnp)) if pnp else 0.1
            else:
                # Board poses alone: the fit's residuals are theirs, its noise theirs.
                stations = [PoseStation(gi, si, o.T_cam_board)
                            for gi, group in enumerate(self.observations)
                            for si, o in enumerate(group) if o.T_cam_board is not None]
                sigma = None
            B0 = mean_pose([self.dataset.groups[s.group][s.station].T_base_end @ X0 @
                            s.T_cam_board for s in stations])
        dataset_stations = [self.dataset.groups[s.group][s.station] for s in stations]
        readings = [st.readings_deg(nominal) for st in dataset_stations]
        approach = [st.approach for st in dataset_stations]
        sides = None if any(a is None for a in approach) else approach
        choice = choose_chain(stations, readings, self.camera, nominal, X0, B0,
                              self.prior.angle_rad, sigma, sides)
        if ref is not None or not self.stations:
            return choice  # refine judged its stations; board poses have no corners to judge
        # No refine judged these stations: one the chosen fit cannot explain (a bumped board,
        # a wrong reading) is dropped, as refine would drop it, and the rest solved again.
        from mmv.calibration.stations import CornerStation

        corner = [s for s in stations if isinstance(s, CornerStation)]
        keep = self._explained(choice.chosen, len(nominal.joints))
        if keep.all():
            return choice
        dropped = tuple((s.group, s.station) for s, k in zip(corner, keep) if not k)
        if keep.sum() < MIN_CHAIN_STATIONS:
            raise GeometryError(f"the chain's fit explains only {int(keep.sum())} of "
                                f"{len(keep)} stations; check the dataset's readings and "
                                "platform.kinematics")
        kept = [s for s, k in zip(corner, keep) if k]
        again = choose_chain(kept, [r for r, k in zip(readings, keep) if k], self.camera,
                             nominal, choice.chosen.X, choice.chosen.T_base_board,
                             self.prior.angle_rad, choice.head.corner_sigma_px,
                             None if sides is None else [a for a, k in zip(sides, keep) if k])
        return replace(again, rejected=dropped)

    @staticmethod
    def _explained(fit: ChainFit, n_joints: int) -> Array:
        """(S,) bool: whether each station's whitened residuals at ``fit`` lie within the
        chi-square tail CHAIN_REJECT_P of their rows less its readings."""
        from mmv.calibration.chi2 import chi2_sf

        assert fit.station_rss is not None and fit.station_rows is not None
        return np.array([chi2_sf(max(int(m) - n_joints, 1), float(x)) >= CHAIN_REJECT_P
                         for x, m in zip(fit.station_rss, fit.station_rows)])

    def prior_sensitivity(self, ref: RefineResult) -> PriorSensitivity | None:
        """X solved again at the robot's noise figures PRIOR_SENSITIVITY_FACTOR smaller and
        larger (:class:`PriorSensitivity`); None without end-pose stations, whose joint-angle
        prior is the encoders' known quantisation."""
        from mmv.calibration.refine import refine_hand_eye

        if not any(s.end_pose is not None for s in self.stations):
            return None
        f = PRIOR_SENSITIVITY_FACTOR
        moves = []
        for scale in (1 / f, f):
            prior = replace(self.prior, rotation_rad=self.prior.rotation_rad * scale,
                            translation_mm=self.prior.translation_mm * scale)
            try:
                X = refine_hand_eye(self.stations, self.camera, prior).X
            except GeometryError as e:
                return PriorSensitivity(f, (np.nan, np.nan), (np.nan, np.nan),
                                        float(np.max(ref.sigma_rotation_deg)),
                                        float(np.max(ref.sigma_translation_mm)), str(e))
            moves.append((float(np.degrees(rotation_error_rad(X[:3, :3], ref.X[:3, :3]))),
                          float(np.linalg.norm(X[:3, 3] - ref.X[:3, 3]))))
        return PriorSensitivity(f, (moves[0][0], moves[1][0]), (moves[0][1], moves[1][1]),
                                float(np.max(ref.sigma_rotation_deg)),
                                float(np.max(ref.sigma_translation_mm)))

    def _check_refinement(self, ref) -> None:
        """GeometryError unless the refinement explains the stations it kept, as read (not
        as it corrected them), with corner residuals near the detections' own
        (:mod:`mmv.calibration.checks`)."""
        kept = {(f.group, f.station) for f in ref.stations}
        used = [s for s in self.stations if (s.group, s.station) in kept]
        check_result_plausible(ref.X, [s.T_base_end for s in used],
                               [s.T_cam_board for s in used], "refine",
                               [f"group {s.group} station {s.station}" for s in used])
        pnp = [self.observations[s.group][s.station].pnp_rms_px for s in used]
        pnp = [v for v in pnp if v is not None and np.isfinite(v)]
        if pnp:
            check_corner_noise(ref.corner_sigma_px, float(np.median(pnp)), "refine")

    def head_prediction(self, choice: HeadChoice, detector: str = DEFAULT_DETECTOR,
                        workers: int = 2) -> HeadPrediction | None:
        """The measure groups' views, which no fit used, predicted by the ideal head's fit and
        by the head's (:func:`mmv.calibration.kinematics.prediction_rms_px`); None without
        measure views that show the board."""
        stations = tuple(tuple(s for s in g if s.image is not None and s.end_pose is None)
                         for g in self.dataset.measure)
        if self.camera is None or not any(stations):
            return None
        found = [o for g in observe(stations, self.dataset, self.camera, self.timings, detector,
                                    workers, board_required=False)
                 for o in g if o.q_px is not None and not o.failure]
        if not found:
            return None
        views = [o.q_px for o in found if o.q_px is not None]
        p_board = self.dataset.board.corners_mm()
        approach = [o.station.approach for o in found]
        rms = []
        for fit in (choice.ideal, choice.head):
            chain = fit.chain()
            readings = [o.station.readings_deg(chain) for o in found]
            rms.append(prediction_rms_px(chain, fit.X, fit.T_base_board, self.camera,
                                         readings, approach, views, p_board))
        fit = choice.head
        sigma = fit.corner_sigma_px
        if not np.isfinite(sigma):
            # Fitted to board poses alone: the held-out views' own corner noise (PnP's).
            pnp = [o.pnp_rms_px for o in found
                   if o.pnp_rms_px is not None and np.isfinite(o.pnp_rms_px)]
            if not pnp:
                return None
            sigma = float(np.median(pnp)) / np.sqrt(2)  # per coordinate
        floor = prediction_floor_px(chain, fit.X, fit.T_base_board, self.camera, readings,
                                    approach, [len(q) for q in views], p_board, sigma,
                                    float(np.degrees(self.prior.angle_rad)))
        return HeadPrediction(len(found), rms[0], rms[1], floor)

    def check_head(self, choice: HeadChoice) -> None:
        """GeometryError unless the head fit's corner residuals are near the detections' own
        (as :meth:`_check_refinement` for the ideal head)."""
        pnp = [o.pnp_rms_px for group in self.observations for o in group
               if o.pnp_rms_px is not None and np.isfinite(o.pnp_rms_px)]
        if pnp:
            check_corner_noise(choice.chosen.corner_sigma_px, float(np.median(pnp)),
                               "refine with the head's parameters")

    def station_solver(self, method: str, group: int | None = None) -> StationSolver:
        """``method`` as a function of the stations it may use, for leave-one-out.

        The paper's methods take each group's remaining stations as a group when at least
        three remain (their motions run between consecutive stations, docs/formats.md),
        OpenCV's every remaining station (they take absolute poses); and the board pose as
        the mean of ``T_base_end @ X @ T_cam_board`` over the same stations.
        """
        from mmv.calibration.refine import refine_hand_eye
        from mmv.calibration.screening import board_from

        needs_corners = registered(method).needs_corners
        min_stations = 3 if registered(method).family == "paper" else 1
        precision_rad = self.groups[0].precision_rad if self.groups else \
            float(np.radians(self.dataset.precision_deg))

        def solve_stations(train: list[CornerStation]) -> tuple[Array, Array]:
            if needs_corners:
                result = refine_hand_eye(train, self.camera, self.prior)
                return result.X, result.T_base_board
            by_group: dict[int, list[CornerStation]] = {}
            for s in train:
                by_group.setdefault(s.group, []).append(s)
            groups = [GroupPoses(g, tuple(s.T_base_end for s in members),
                                 tuple(s.T_cam_board for s in members), precision_rad)
                      for g, members in sorted(by_group.items()) if len(members) >= min_stations]
            X = solve_poses(groups, method, group).X
            return X, board_from(train, X)

        return solve_stations

    def leave_one_out(self, method: str, group: int | None = None) -> LeaveOneOut:
        """Each station's corners predicted by ``method`` solved without it."""
        # Imported where used: a plain calibrate does without (a few ms before detection).
        from mmv.calibration.crossval import leave_one_station_out

        t0 = time.perf_counter()
        loo = leave_one_station_out(self.stations, self.camera,
                                    self.station_solver(method, group))
        self.timings.add("leave-one-out", time.perf_counter() - t0)
        return loo

    def cross_validate(self, k: int, full: HandEyeResult) -> CrossValidation:
        """K-fold cross-validation over the groups of the refinement ``full``."""
        from mmv.calibration.crossval import cross_validate

        if full.refinement is None:
            raise InputError(f"cross-validation needs the refinement, got {full.method}")
        t0 = time.perf_counter()
        cv = cross_validate(self.stations, self.camera, self.prior, k, full.refinement)
        self.timings.add("cross-validation", time.perf_counter() - t0)
        return cv


@dataclass(frozen=True)
class CalibrationRun:
    """Everything ``mmv calibrate`` produced."""

    result: HandEyeResult
    camera: CameraModel | None
    intrinsics: IntrinsicsResult | None
    observations: tuple[tuple[Observation, ...], ...]
    timings: Timings
    cross_validation: CrossValidation | None = None
    leave_one_out: LeaveOneOut | None = None
    notes: tuple[str, ...] = ()  # what the run did other than asked, first in the summary
    screening: RobotScreening | None = None  # a robot's screening delta (None: encoders)
    # What the motions say is wrong with the inputs (mmv.calibration.consistency).
    findings: tuple[str, ...] = ()
    prior_sensitivity: PriorSensitivity | None = None  # refine on a robot's stations
    head: HeadChoice | None = None  # --kinematics: the ideal head against the fitted one
    # --kinematics: the measure views, which no fit used, predicted by each.
    head_prediction: HeadPrediction | None = None

    @property
    def X(self):
        """(4, 4) the calibration's X: the head fit's where its parameters earned their place
        (--kinematics), else the solver's."""
        if self.head is not None and (self.head.head_chosen or not self.head.nominal_is_ideal):
            return self.head.chosen.X
        return self.result.X

    @property
    def refinement(self):
        """The refinement's whole result (method refine), else None."""
        return self.result.refinement


def what_kinematics_changes(session: Session, ref: RefineResult | None) -> str:
    """What ``--kinematics`` would change, in a phrase, for a refinement the ideal head does
    not explain: the head fit is run (a few seconds) and its X compared with refine's, in
    the head fit's own sigmas, with whether its parameters earn their place."""
    if ref is None or session.camera is None:
        return "--kinematics fits the head's parameters with X"
    try:
        choice = session.choose_head(ref)
    except MmvError as e:
        return f"--kinematics fits the head's parameters with X (here it could not: {e})"
    fit = choice.head
    turn = float(np.degrees(rotation_error_rad(fit.X[:3, :3], ref.X[:3, :3])))
    shift = float(np.linalg.norm(fit.X[:3, 3] - ref.X[:3, 3]))
    sd = np.sqrt(np.diag(fit.covariance))
    verdict = ("they earn their place" if choice.head_chosen else
               "they do not earn their place, so X would stay refine's")
    return (f"--kinematics fits the head's parameters with X: here it moves X by {turn:.3f} "
            f"deg and {shift:.2f} mm (its sigma with them {np.degrees(np.linalg.norm(sd[:3])):.3f} "
            f"deg, {np.linalg.norm(sd[3:]):.2f} mm), and {verdict} (chi-square "
            f"{choice.statistic:.1f} on {choice.dof}, p = {choice.p:.2g})")


def calibrate_dataset(dataset: Dataset, method: str = "refine", group: int | None = None,
                      detector: str = DEFAULT_DETECTOR, workers: int = 2,
                      cross_validate_k: int | None = None,
                      leave_one_out: bool = False,
                      warn: Callable[[str], None] | None = None,
                      kinematics: bool = False) -> CalibrationRun:
    """The whole of ``mmv calibrate``: camera, observations, screening and the solver.

    With ``cross_validate_k`` (refine only) also a K-fold cross-validation over the groups;
    on a dataset of end-pose stations (a robot arm, often one group) it also gives, and where
    the groups are too few for K folds only gives, the leave-one-station-out prediction.
    ``leave_one_out`` asks for that prediction with any method. ``warn`` is called with
    each of :meth:`Session.board_warnings` once the boards are detected, and with the
    intrinsics' warnings where the session calibrated them, before the solve (which such a
    board may make fail).
    """
    info = registered(method)
    if cross_validate_k is not None and not info.has_covariance:
        raise InputError(f"cross-validation needs the refinement (refine), got {method}")
    if not dataset.groups:
        raise GeometryError(f"{dataset.root / 'dataset.json'}: groups: the dataset has no "
                            "calibration groups")
    t_start = time.perf_counter()
    session = Session.open(dataset, detector, workers)
    if warn is not None:
        for warning in session.board_warnings():
            warn(warning)
        # Intrinsics calibrated from the dataset's intrinsics_images: what the views fail to
        # determine, said before the hand-eye inherits it.
        for warning in (session.intrinsics.warnings if session.intrinsics is not None else ()):
            warn(f"intrinsics: {warning}")
    # Said after the solve, or as the likely cause of its refusal: a failure is one line.
    findings = tuple(motion_findings(session.observations, session.dataset))
    method, note = session.default_method(method)
    if note and cross_validate_k is not None:
        raise InputError("cross-validation needs detected corners (refine), and this "
                         "dataset gives board poses only")
    through_chain = session.dataset.chain is not None and registered(method).needs_corners \
        and any(st.end_pose is None for g in session.dataset.groups for st in g)
    if through_chain:
        # refine models the ideal head's two readings; the dataset's chain is another.
        if not kinematics or cross_validate_k is not None:
            raise InputError(
                f"platform.kinematics describes a chain other than the ideal pan/tilt head, "
                f"and {method} models the ideal head's two readings only: "
                f"run with --kinematics (X fitted through the chain, with its parameters "
                f"where the data ask for them), or --method {POSE_FALLBACK} (a pose-based "
                "method on the chain's poses)" +
                ("; cross-validation needs refine" if cross_validate_k is not None else ""))
        method = POSE_FALLBACK  # the chain's fit starts from it
        note = (f"X is fitted through the dataset's chain (platform.kinematics), from "
                f"{POSE_FALLBACK}'s start")
    t0 = time.perf_counter()
    misfit = None
    try:
        try:
            result = session.solve(method, group)
        except ModelMisfitError as e:
            if not kinematics:
                raise
            # The ideal head does not explain the stations: the head's own parameters may.
            misfit = e
            result = session.solve(method, group, keep_all=True)
    except GeometryError as e:
        # The solver's failure is the symptom; motions that disagree, the likely cause (a
        # scale they agree under cannot make a solver refuse).
        causes = [f for f in findings if disagreement(f)]
        if not causes:
            raise
        raise GeometryError(f"{e}; the likely cause: {causes[0]}") from e
    session.timings.add("screening and solve", time.perf_counter() - t0)
    if not session.end_poses and session.dataset.setup == "eye_in_hand":
        findings += tuple(diagnose_pan_tilt_hand_eye(result.X))
    head = joint_misfit_finding(result.refinement.joint_misfit
                                if result.refinement is not None else None)
    if head is not None:
        if kinematics:
            findings += (head,)
        elif warn is None:
            # No one to tell (a study, a benchmark): not worth the head fit's seconds.
            findings += (head + "; --kinematics fits the head's parameters with X",)
        else:
            t0 = time.perf_counter()
            findings += (head + "; " + what_kinematics_changes(session, result.refinement),)
            session.timings.add("what --kinematics would change", time.perf_counter() - t0)
    if warn is not None:
        for finding in findings:
            warn(finding)
    crossval = loo = None
    if cross_validate_k is not None and (not session.end_poses or
                                         cross_validate_k <= len(result.used_groups)):
        crossval = session.cross_validate(cross_validate_k, result)
    if leave_one_out or (cross_validate_k is not None and session.end_poses):
        loo = session.leave_one_out(method, group)
    sensitivity = None
    if result.refinement is not None:
        t0 = time.perf_counter()
        sensitivity = session.prior_sensitivity(result.refinement)
        if sensitivity is not None:
            session.timings.add("prior sensitivity", time.perf_counter() - t0)
    head = prediction = None
    if kinematics:
        pose_only = not session.stations
        if (result.refinement is None and not (through_chain or pose_only)) or \
                session.end_poses or session.dataset.setup != "eye_in_hand":
            raise InputError("--kinematics fits a pan/tilt head's axes with X: it needs "
                             "--method refine and pan/tilt stations (pitch and yaw readings) "
                             "with the camera on the head")
        t0 = time.perf_counter()
        head = session.choose_head(result.refinement, result)
        if through_chain and not pose_only:
            session.check_head(head)
        session.timings.add("head kinematics", time.perf_counter() - t0)
        t0 = time.perf_counter()
        prediction = session.head_prediction(head, detector, workers)
        if prediction is not None:
            session.timings.add("head: held-out views", time.perf_counter() - t0)
        if misfit is not None:
            if not head.head_chosen:
                raise ModelMisfitError(f"{misfit}; fitting the head's parameters did not "
                                       f"explain them either (chi-square "
                                       f"{head.statistic:.1f} on {head.dof}, p = "
                                       f"{head.p:.2g})") from misfit
            session.check_head(head)
            finding = ("refine with the ideal head refused: too many stations stood out "
                       "against it; the head's own parameters explain them, and X is the "
                       "head fit's")
            findings += (finding,)
            if warn is not None:
                warn(finding)
    session.timings.add("total", time.perf_counter() - t_start)
    return CalibrationRun(result, session.camera, session.intrinsics, session.observations,
                          session.timings, crossval, loo, (note,) if note else (),
                          session.screening, findings, sensitivity, head, prediction)
