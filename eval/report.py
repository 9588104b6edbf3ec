"""The evaluation report: one self-contained HTML page that says whether to trust a calibration.

``mmv report`` (issue 6). The corners are detected once; every available method then solves the
same groups, and, when the dataset has ``measure`` triples, each result triangulates them
(method.md, "Measuring"). The page follows the issue's order: summary, screening (paper Table
1), methods side by side, measurement (paper Table 2), residuals, and advice from the paper's
section 2. Images are matplotlib (Agg) PNGs inlined as base64 so the page opens offline and
asks nothing of any network or file. Frames and units: ``docs/conventions.md``.
"""

from __future__ import annotations

import base64
import html
import io
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.geometry import (
    axis_angle_from_matrix,
    invert,
    project_to_so3,
    rotation_error_rad,
    transform,
)
from mmv.calibration.handeye import GroupVerdict, screen_group
from mmv.dataset import Dataset, load_dataset, load_json
from mmv.errors import InputError, MmvError
from mmv.pipeline import rejected_views
from mmv.results import X_from_json, load_calibration

Array = NDArray[np.float64]

SECTION_TITLES = ("Summary", "Screening", "Methods", "Measurement", "Residuals", "Advice")

# The order a result is chosen in when --methods does not say: the joint refinement once it
# exists (issue 5 makes it the most accurate), then the paper's method, then its fallbacks.
PREFERENCE = ("refine", "bm", "lm", "park", "tsai", "horaud", "daniilidis", "shah", "li",
              "andreff", "cm")

# Paper sec. 2 / Table 3: the translation error grows from 1.7 mm at 0.5 m to 27.5 mm at 1.3 m,
# and the paper works at 0.5-0.7 m; beyond that the report says to move the board closer.
FAR_BOARD_MM = 700.0
# The paper's motions are 10 deg, "as large as the image allows"; smaller ones amplify the
# encoder's angle error in X.
SMALL_MOTION_DEG = 10.0
# The paper uses 7 groups; with fewer the least squares has little to average.
FEW_GROUPS = 7
# Corner residuals predicted from the encoders: well under a pixel for a good X (corner noise
# ~0.1 px plus the encoders' quantisation); beyond this the verdict flags them.
RESIDUAL_WARN_PX = 1.0
# Methods that disagree with the chosen one by more than this are worth a look, when the
# chosen method gives no uncertainty of its own; when it does, its largest 1 sigma per axis
# beyond these is.
SPREAD_WARN_DEG = 0.2
SPREAD_WARN_MM = 5.0
SIGMA_WARN_DEG = 0.1
SIGMA_WARN_MM = 1.0
# On end-pose datasets: a chosen method whose held-out prediction is this much worse than
# the best method's.
HELD_OUT_WARN_RATIO = 1.25
# A board spanning less than this share of the image width leaves accuracy unused (the
# paper's 30 mm board at 0.6 m spans about 20%).
SMALL_FILL = 0.15
# Methods drawn in the point-to-plane histogram.
HISTOGRAM_METHODS = 4
# Coverage grid of the image for the coverage map and its share figure.
COVERAGE_CELLS = (12, 10)


@dataclass(frozen=True)
class MethodOutcome:
    """One method's hand-eye result, or why it failed.

    Attributes
    ----------
    method : str
        Its name (``"bm (file)"`` for a result read from ``--calibration``).
    X : (4, 4) float or None
        ``T_end_cam``; None when the method failed.
    used_groups : tuple of int
    sigma_rotation_deg, sigma_translation_mm : (3,) float or None
        1 sigma per axis, when the method reports it.
    failure : str
        Why it failed ("" when it did not).
    seconds : float
        Time of the solve alone (the detection is shared).
    """

    method: str
    X: Array | None
    used_groups: tuple[int, ...]
    sigma_rotation_deg: Array | None
    sigma_translation_mm: Array | None
    failure: str
    seconds: float

    @property
    def ok(self) -> bool:
        return self.X is not None


@dataclass(frozen=True)
class MeasureOutcome:
    """One measure triple triangulated with one method's X.

    ``truth_rms_mm`` is the RMS distance of the corners to the simulator's true corners
    (``truth.json``), NaN when there is no truth.
    """

    method: str
    triple: int
    measurement: object | None  # mmv.measure.BoardMeasurement
    failure: str
    truth_rms_mm: float


@dataclass(frozen=True)
class StationResidual:
    """The corners of one station predicted from its encoder reading and the chosen X.

    Attributes
    ----------
    group, station : int
    q_px : (N, 2) float, px
        Observed corners (detected; for ``board_pose`` stations, the recorded pose projected).
    residual_px : (N, 2) float, px
        Observed minus predicted, ``predicted = project(inv(X) inv(T_base_end) T_base_board)``.
    rms_px : float, px
    pnp_rms_px : float or None, px
        The board pose's own fit, which no hand-eye error enters.
    detected : bool
        Whether ``q_px`` came from the image.
    """

    group: int
    station: int
    q_px: Array
    residual_px: Array
    rms_px: float
    pnp_rms_px: float | None
    detected: bool


@dataclass(frozen=True)
class Advice:
    """One piece of advice: ``level`` is "ok", "warn" or "bad"; ``text`` has the numbers."""

    level: str
    topic: str
    text: str


@dataclass(frozen=True)
class ReportData:
    """Everything the page shows; :func:`render_report` only formats it."""

    dataset: Dataset
    camera: CameraModel
    camera_source: str
    observations: tuple
    verdicts: tuple[GroupVerdict, ...]
    outcomes: tuple[MethodOutcome, ...]
    chosen: MethodOutcome
    X_true: Array | None
    measurements: tuple[MeasureOutcome, ...]
    residuals: tuple[StationResidual, ...]
    T_base_board: Array | None
    board_distance_mm: float
    board_fill: float
    advice: tuple[Advice, ...]
    verdict: tuple[str, str]
    timings_s: dict
    # End-pose datasets (robot arms, where no truth exists): method -> leave-one-station-out.
    leave_one_out: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# Computation


def solve_method(groups: list, method: str, observations: tuple, camera: CameraModel,
                 dataset: Dataset):
    """One method on the shared detections: ``(result, refinement or None)``.

    The report's one method dispatch (the distance study borrows it): the joint refinement
    works on the corners, every other method on the group poses.
    """
    from mmv import pipeline

    if method == "refine":
        return pipeline.solve_refine(observations, groups, camera, dataset)
    return pipeline.solve(groups, method), None


def run_methods(methods: Sequence[str], groups: list, observations: tuple,
                camera: CameraModel, dataset: Dataset) -> list[MethodOutcome]:
    """Solve the same groups with each method; a failure is recorded, not raised.

    Only the refinement gives a 1 sigma.
    """
    out = []
    for method in methods:
        t0 = time.perf_counter()
        try:
            res, refinement = solve_method(groups, method, observations, camera, dataset)
        except MmvError as e:
            out.append(MethodOutcome(method, None, (), None, None, str(e),
                                     time.perf_counter() - t0))
            continue
        rot, tra = (None, None) if refinement is None else \
            (refinement.sigma_rotation_deg, refinement.sigma_translation_mm)
        out.append(MethodOutcome(method, np.asarray(res.X, float), tuple(res.used_groups),
                                 rot, tra, "", time.perf_counter() - t0))
    return out


def default_methods() -> tuple[str, ...]:
    """Every method of ``mmv.pipeline.METHODS``, in :data:`PREFERENCE` order."""
    from mmv.pipeline import METHODS

    ordered = [m for m in PREFERENCE if m in METHODS]
    return tuple(ordered + [m for m in METHODS if m not in ordered])


def check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    """Refuse unknown names, naming them and the known ones."""
    from mmv.pipeline import METHODS

    methods = tuple(m.strip() for m in methods if m.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"--methods: unknown method(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose from {', '.join(METHODS)}")
    return methods


def board_pose_in_base(observations: tuple, X: Array) -> Array | None:
    """(4, 4) ``T_base_board`` averaged over every observed station (the board never moves).

    Each station gives ``T_base_end @ X @ T_cam_board``; the rotations are averaged by
    projecting their sum onto SO(3), the translations by their mean.
    """
    poses = [o.T_base_end @ X @ o.T_cam_board for g in observations for o in g
             if o.T_cam_board is not None]
    if not poses:
        return None
    R = project_to_so3(sum(T[:3, :3] for T in poses))
    return transform(R, np.mean([T[:3, 3] for T in poses], axis=0))


def station_residuals(observations: tuple, X: Array, T_base_board: Array,
                      camera: CameraModel, p_board_mm: Array) -> list[StationResidual]:
    """Every station's corners against those predicted from its encoders and X."""
    out = []
    for gi, g in enumerate(observations):
        for si, o in enumerate(g):
            if o.T_cam_board is None:
                continue
            detected = o.q_px is not None
            p_board = o.p_board_mm if detected else p_board_mm
            q = o.q_px if detected else project_from(o.T_cam_board, p_board, camera)
            pred = project_from(invert(X) @ invert(o.T_base_end) @ T_base_board, p_board,
                                camera)
            r = q - pred
            out.append(StationResidual(gi, si, q, r, float(np.sqrt(np.mean(np.sum(r**2, 1)))),
                                       o.pnp_rms_px, detected))
    return out


def _truth(dataset: Dataset) -> dict | None:
    path = dataset.root / "truth.json"
    return load_json(path, "truth file") if path.is_file() else None


def measure_all(outcomes: Sequence[MethodOutcome], measure_obs: tuple, camera: CameraModel,
                dataset: Dataset, truth_corners_mm: Array | None) -> list[MeasureOutcome]:
    """Triangulate every measure triple with every successful method (detected once)."""
    from mmv.measure import common_corners, measure_triple

    out = []
    for oc in outcomes:
        if not oc.ok:
            continue
        for ti, obs in enumerate(measure_obs):
            found = [o for o in obs if o.q_px is not None]
            if len(found) < 2:
                reasons = "; ".join(o.failure or "no corners (board_pose station)"
                                    for o in obs if o.q_px is None)
                out.append(MeasureOutcome(oc.method, ti, None,
                                          f"board found in fewer than two views: {reasons}",
                                          float("nan")))
                continue
            ids, found = common_corners(found)
            try:
                m = measure_triple([o.q_px for o in found], [o.T_base_end for o in found],
                                   oc.X, camera, dataset.board, ids=ids)
            except MmvError as e:
                out.append(MeasureOutcome(oc.method, ti, None, str(e), float("nan")))
                continue
            err = float("nan")
            if truth_corners_mm is not None and \
                    truth_corners_mm.shape == (dataset.board.n_corners, 3):
                d = np.linalg.norm(m.points_base_mm - truth_corners_mm[m.ids], axis=1)
                err = float(np.sqrt(np.nanmean(d**2)))
            out.append(MeasureOutcome(oc.method, ti, m, "", err))
    return out


def board_geometry(observations: tuple, dataset: Dataset,
                   camera: CameraModel) -> tuple[float, float]:
    """Median distance of the board centre from the camera (mm) and share of image width
    its corners span, over every observed station."""
    centre = np.append(dataset.board.corners_mm().mean(axis=0), 1.0)
    p_board = dataset.board.corners_mm()
    dist, fill = [], []
    for g in observations:
        for o in g:
            if o.T_cam_board is None:
                continue
            dist.append(float(np.linalg.norm((o.T_cam_board @ centre)[:3])))
            if camera is None:
                continue
            q = o.q_px if o.q_px is not None else project_from(o.T_cam_board, p_board, camera)
            fill.append(float(np.ptp(q[:, 0]) / camera.image_size[0]))
    if not dist:
        return float("nan"), float("nan")
    return float(np.median(dist)), float(np.median(fill)) if fill else float("nan")


def _fov_deg(camera: CameraModel) -> tuple[float, float]:
    w, h = camera.image_size
    return (float(np.degrees(2 * np.arctan(w / 2 / camera.K[0, 0]))),
            float(np.degrees(2 * np.arctan(h / 2 / camera.K[1, 1]))))


def advise(dataset: Dataset, camera: CameraModel, verdicts: Sequence[GroupVerdict],
           distance_mm: float, fill: float, residuals: Sequence[StationResidual]) -> list[Advice]:
    """What to change in the capture, from the paper's section 2, with the numbers."""
    out: list[Advice] = []
    cols, rows = dataset.board.inner_corners
    s = dataset.board.square_mm
    # The plate spans the pattern plus a square on each side (the simulator's plate too).
    plate_mm = max(cols + 1, rows + 1) * s
    fov_h, fov_v = _fov_deg(camera) if camera is not None else (np.nan, np.nan)
    if np.isfinite(distance_mm) and camera is not None:
        # Nearest distance at which the plate still fits the shorter field of view with room
        # for the motion: the plate's angular size plus the motion must stay inside the FOV.
        near_mm = plate_mm / 2 / np.tan(np.radians(max(fov_v - SMALL_MOTION_DEG, 5.0)) / 2)
        if distance_mm > FAR_BOARD_MM:
            out.append(Advice(
                "warn" if distance_mm < 1.5 * FAR_BOARD_MM else "bad", "Board distance",
                f"The board is {distance_mm / 1000:.2f} m from the camera. The paper's Table 3 "
                f"measured the hand-eye translation error growing from 1.7 mm at 0.5 m to "
                f"27.5 mm at 1.3 m: the platform's angle errors move the camera by an amount "
                f"that grows with distance. Move the board closer, to about "
                f"{max(near_mm, 400.0) / 1000:.2f}-{FAR_BOARD_MM / 1000:.1f} m (the nearest "
                f"at which this {plate_mm:.0f} mm plate still fits the {fov_v:.0f} deg "
                f"vertical field of view with a {SMALL_MOTION_DEG:.0f} deg motion), or use a "
                f"smaller board close up."))
        else:
            out.append(Advice("ok", "Board distance",
                              f"The board is {distance_mm / 1000:.2f} m from the camera, "
                              f"within the paper's 0.5-0.7 m working range."))
    if np.isfinite(fill) and fill < SMALL_FILL:
        out.append(Advice("warn", "Board size in the image",
                          f"The board's corners span {100 * fill:.0f}% of the image width; "
                          f"bring it closer or use larger squares so it fills more of the "
                          f"image (PnP, and so every camera motion B, gets more accurate)."))
    angles = [a for v in verdicts for a in v.theta_A_deg]
    if angles:
        smallest = float(min(angles))
        board_deg = float(np.degrees(2 * np.arctan(plate_mm / 2 / distance_mm))) \
            if np.isfinite(distance_mm) else float("nan")
        room = fov_v - board_deg
        if smallest < SMALL_MOTION_DEG - 0.05:
            room_text = (f"; with the plate covering {board_deg:.0f} deg of the "
                         f"{fov_v:.0f} deg vertical field of view there is room for about "
                         f"{max(room, 0):.0f} deg" if np.isfinite(room) else "")
            out.append(Advice(
                "warn", "Motion angles",
                f"The smallest end motion turns {smallest:.3f} deg. The paper shows the "
                f"hand-eye error falls as the rotation angle grows; make the pitch and yaw "
                f"steps as large as the image allows (the paper uses 10 deg){room_text}."))
        else:
            out.append(Advice("ok", "Motion angles",
                              f"The end motions turn {smallest:.3f}-{max(angles):.3f} deg, at "
                              f"least the paper's 10 deg."))
    kept = sum(v.kept for v in verdicts)
    n = len(verdicts)
    group_notes = []
    if n < FEW_GROUPS:
        group_notes.append(f"The dataset has {n} groups; the paper captures {FEW_GROUPS}: "
                           f"capture {FEW_GROUPS - n} more from other start poses.")
    if kept < min(3, n):
        group_notes.append(f"Only {kept} of {n} groups pass the paper's screening (theta_B "
                           f"within theta_A +- {2 * dataset.precision_deg:.3f} deg), so bm "
                           f"rests on few groups; lm and refine use them all.")
    if group_notes:
        out.append(Advice("warn", "Groups", " ".join(group_notes)))
    else:
        out.append(Advice("ok", "Groups", f"{kept} of {n} groups pass the screening."))
    if residuals:
        worst = max(residuals, key=lambda r: r.rms_px)
        if worst.rms_px > RESIDUAL_WARN_PX:
            out.append(Advice(
                "warn", "Residuals",
                f"Group {worst.group} station {worst.station} is predicted {worst.rms_px:.2f} "
                f"px RMS from its encoder reading (limit {RESIDUAL_WARN_PX:g} px): check that "
                f"station for a slip between encoder and camera or a blurred image, and "
                f"recapture its group."))
    return out


def _verdict(chosen: MethodOutcome, outcomes: Sequence[MethodOutcome],
             residuals: Sequence[StationResidual], X_true: Array | None,
             n_groups: int, leave_one_out: dict | None = None) -> tuple[str, str]:
    """("ok"|"warn"|"bad", one line) on the chosen result.

    It rests on the chosen result's own evidence: its 1 sigma when the method gives one, the
    residuals predicted from the encoders, and, on end-pose datasets, how well it predicts
    held-out stations against the best method. How far the other methods lie from it only
    counts when the method has no uncertainty of its own: a correct refine is not made
    doubtful by a paper method that is a degree off.
    """
    if not chosen.ok:
        return "bad", f"No result: {chosen.method} failed ({chosen.failure})."
    worries = []
    if len(chosen.used_groups) < min(3, n_groups):
        worries.append(f"only {len(chosen.used_groups)} of {n_groups} groups used")
    if residuals:
        med = float(np.median([r.rms_px for r in residuals]))
        if med > RESIDUAL_WARN_PX:
            worries.append(f"median residual {med:.2f} px")
    # The median over the other methods: one weak solver (cm's single group, an OpenCV
    # method that struggles with pure rotations) does not move it.
    others = [oc for oc in outcomes if oc.ok and oc is not chosen and oc.method != "cm"]
    spread_deg = float(np.median([np.degrees(rotation_error_rad(oc.X[:3, :3], chosen.X[:3, :3]))
                                  for oc in others])) if others else 0.0
    spread_mm = float(np.median([np.linalg.norm(oc.X[:3, 3] - chosen.X[:3, 3])
                                 for oc in others])) if others else 0.0
    own_sigma = chosen.sigma_rotation_deg is not None and chosen.sigma_translation_mm is not None
    if own_sigma:
        sr = float(np.max(chosen.sigma_rotation_deg))
        st = float(np.max(chosen.sigma_translation_mm))
        if sr > SIGMA_WARN_DEG or st > SIGMA_WARN_MM:
            worries.append(f"its own 1 sigma is {sr:.3f} deg / {st:.2f} mm")
    elif spread_deg > SPREAD_WARN_DEG or spread_mm > SPREAD_WARN_MM:
        worries.append(f"it gives no uncertainty of its own, and the other methods differ from "
                       f"it by {spread_deg:.3f} deg / {spread_mm:.1f} mm (median)")
    loo = leave_one_out or {}
    base = chosen.method.removesuffix(" (file)")
    if base in loo and np.isfinite(loo[base].rms_px):
        best = min((r.rms_px, m) for m, r in loo.items() if np.isfinite(r.rms_px))
        if best[1] != base and loo[base].rms_px > HELD_OUT_WARN_RATIO * best[0]:
            worries.append(f"{best[1]} predicts held-out stations better ({best[0]:.3f} px "
                           f"against {loo[base].rms_px:.3f} px)")
    facts = (f"{chosen.method} on {len(chosen.used_groups)} of {n_groups} groups"
             + (f", median residual {np.median([r.rms_px for r in residuals]):.3f} px"
                if residuals else "")
             + (f", 1 sigma {np.max(chosen.sigma_rotation_deg):.3f} deg / "
                f"{np.max(chosen.sigma_translation_mm):.2f} mm" if own_sigma else "")
             + (f", held-out prediction {loo[base].rms_px:.3f} px" if base in loo else ""))
    if X_true is not None:
        err_deg = np.degrees(rotation_error_rad(chosen.X[:3, :3], X_true[:3, :3]))
        err_mm = np.linalg.norm(chosen.X[:3, 3] - X_true[:3, 3])
        facts += f"; against truth {err_deg:.4f} deg, {err_mm:.2f} mm"
    if not worries:
        return "ok", f"Trust it: {facts}; the other methods differ from it by " \
                     f"{spread_deg:.3f} deg / {spread_mm:.1f} mm (median)."
    level = "bad" if len(worries) > 1 else "warn"
    return level, f"Use with care: {'; '.join(worries)} ({facts})."


def collect_report(dataset_dir: Path, calibration_path: Path | None = None,
                   methods: Sequence[str] | None = None, *, detector: str = "sb",
                   workers: int = 2) -> ReportData:
    """Detect once, solve with every method, measure with each, and derive the advice.

    Parameters
    ----------
    dataset_dir : folder with ``dataset.json`` (and ``truth.json`` when simulated).
    calibration_path : a ``calibration.json`` to report on; its X is the chosen result and its
        camera is used. Without it the first method of ``methods`` that succeeds is chosen.
    methods : names from ``mmv.pipeline.METHODS``; default all, in :data:`PREFERENCE` order.
    detector, workers : as for ``mmv calibrate``.
    """
    from mmv.measure import check_camera
    from mmv.pipeline import Timings, group_poses, observe, resolve_camera

    t_start = time.perf_counter()
    methods = default_methods() if methods is None else check_methods(methods)
    dataset = load_dataset(Path(dataset_dir))
    if not dataset.groups:
        raise InputError(f"{dataset.root / 'dataset.json'}: groups: the dataset has no "
                         "calibration groups to report on")
    timings = Timings()
    calibration = load_calibration(calibration_path) if calibration_path else None
    if calibration is not None:
        if calibration.camera is not None or dataset.measure:
            check_camera(dataset, calibration)
        camera, source = calibration.camera, f"from {calibration.path.name}"
        if camera is None:
            camera, source = dataset.camera, "from dataset.json"
    else:
        camera, intr = resolve_camera(dataset, timings, detector, workers)
        source = "from dataset.json" if intr is None else \
            f"calibrated from {len(dataset.intrinsics_images)} images, RMS {intr.rms_px:.3f} px"
    observations = observe(dataset.groups, dataset, camera, timings, detector, workers)
    groups = group_poses(observations, dataset.precision_deg)
    verdicts = tuple(screen_group(g) for g in groups)
    t0 = time.perf_counter()
    outcomes = run_methods(methods, groups, observations, camera, dataset)
    timings.add("solve (all methods)", time.perf_counter() - t0)
    if calibration is not None:
        rot, tra = _file_sigmas(calibration.raw)
        used = tuple(calibration.raw.get("used_groups", ()))
        chosen = MethodOutcome(f"{calibration.method} (file)", calibration.X, used, rot, tra,
                               "", 0.0)
        outcomes = [chosen] + outcomes
    else:
        chosen = next((o for o in outcomes if o.ok), outcomes[0])

    truth = _truth(dataset)
    X_true = X_from_json(truth["hand_eye"]) if truth and "hand_eye" in truth else None
    truth_corners = np.asarray(truth["corners_base_mm"], float) \
        if truth and "corners_base_mm" in truth else None

    measurements: list[MeasureOutcome] = []
    if dataset.measure:
        t0 = time.perf_counter()
        try:
            measure_obs = observe(dataset.measure, dataset, camera, timings, detector, workers)
        except InputError as e:
            # A measure set whose boards are never found is a result of the report, not a
            # reason to lose the calibration pages.
            measure_obs = ()
            measurements.append(MeasureOutcome(chosen.method, -1, None, str(e), float("nan")))
        measurements += measure_all(outcomes, measure_obs, camera, dataset, truth_corners)
        timings.add("measurement (all methods)", time.perf_counter() - t0)

    p_board = dataset.board.corners_mm()
    T_base_board = board_pose_in_base(observations, chosen.X) if chosen.ok else None
    residuals = station_residuals(observations, chosen.X, T_base_board, camera, p_board) \
        if T_base_board is not None and camera is not None else []
    distance_mm, fill = board_geometry(observations, dataset, camera)
    advice = advise(dataset, camera, verdicts, distance_mm, fill, residuals)
    loo = {}
    if any(s.end_pose is not None for g in dataset.groups for s in g) and \
            any(o.q_px is not None for g in observations for o in g):
        t0 = time.perf_counter()
        loo = leave_one_out_all(outcomes, observations, camera, dataset)
        timings.add("leave-one-out (all methods)", time.perf_counter() - t0)
    verdict = _verdict(chosen, outcomes, residuals, X_true, len(verdicts), loo)
    timings.add("total", time.perf_counter() - t_start)
    return ReportData(dataset, camera, source, observations, verdicts, tuple(outcomes), chosen,
                      X_true, tuple(measurements), tuple(residuals), T_base_board, distance_mm,
                      fill, tuple(advice), verdict, dict(timings.steps), loo)


def leave_one_out_all(outcomes: Sequence[MethodOutcome], observations: tuple,
                      camera: CameraModel, dataset: Dataset) -> dict:
    """Leave-one-station-out prediction of every method that gave a result (not a file's)."""
    from mmv.calibration.crossval import leave_one_station_out
    from mmv.pipeline import METHODS, corner_stations, station_solver

    stations = corner_stations(observations, dataset.setup)
    return {oc.method: leave_one_station_out(stations, camera,
                                             station_solver(oc.method, camera, dataset))
            for oc in outcomes if oc.ok and oc.method in METHODS}


def _file_sigmas(raw: dict) -> tuple[Array | None, Array | None]:
    """1 sigma of a calibration file: ``hand_eye_sigma``, as ``mmv.results.refinement_json``
    writes it (only refine gives one)."""
    sigma = raw.get("hand_eye_sigma") or {}
    rot, tra = sigma.get("rotation_deg"), sigma.get("translation_mm")
    if rot is None or tra is None:
        return None, None
    return np.asarray(rot, float), np.asarray(tra, float)


# ---------------------------------------------------------------------------------------------
# Figures (matplotlib, Agg, no pyplot state so reports can be built in threads)


def new_figure(width_in: float = 7.0, height_in: float = 3.2):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=110, layout="constrained")


def png_data_uri(fig) -> str:
    """A figure as a ``data:image/png;base64,...`` URI."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def plot_screening(verdicts: Sequence[GroupVerdict], delta_deg: float) -> str:
    """theta_B - theta_A per motion against the +- 2 delta band (paper sec. 3.1)."""
    fig = new_figure(7.0, 3.0)
    ax = fig.add_subplot()
    ax.axhspan(-2 * delta_deg, 2 * delta_deg, color="#cfe8cf", label=f"+-2 delta = "
               f"+-{2 * delta_deg:.3f} deg")
    labels, x = [], 0
    for v in verdicts:
        for k, a in enumerate(v.theta_A_deg):
            labels.append(f"g{v.index} m{k + 1}")
            if v.theta_B_deg is not None:
                d = v.theta_B_deg[k] - a
                inside = abs(d) < 2 * delta_deg
                ax.plot(x, d, "o" if inside else "x", color="#1a7f37" if inside else "#c62828",
                        ms=7, mew=2)
            x += 1
    ax.axhline(0, color="0.4", lw=0.8)
    ax.set_xticks(range(len(labels)), labels, rotation=60 if len(labels) > 14 else 0,
                  fontsize=8)
    ax.set_ylabel("theta_B - theta_A (deg)")
    ax.set_title("Screening: camera angle minus end angle, per motion", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return png_data_uri(fig)


def plot_board_3d(m, square_mm: float) -> str:
    """Triangulated corners (base frame) with their TLS plane."""
    fig = new_figure(5.0, 4.2)
    ax = fig.add_subplot(projection="3d")
    p = m.points_base_mm
    ok = ~np.isnan(p).any(axis=1)
    d = m.metrics.plane_distance_mm
    sc = ax.scatter(p[ok, 0], p[ok, 1], p[ok, 2], c=d[ok], cmap="coolwarm", s=18,
                    depthshade=False)
    n, c = m.metrics.plane_normal, m.metrics.plane_point_mm
    u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    rel = p[ok] - c
    su, sv = rel @ u, rel @ v
    gu, gv = np.meshgrid(np.linspace(su.min() - square_mm / 2, su.max() + square_mm / 2, 8),
                         np.linspace(sv.min() - square_mm / 2, sv.max() + square_mm / 2, 8))
    plane = c + gu[..., None] * u + gv[..., None] * v
    ax.plot_surface(plane[..., 0], plane[..., 1], plane[..., 2], alpha=0.25, color="#4c72b0",
                    linewidth=0)
    ax.set_xlabel("x (mm)", fontsize=8)
    ax.set_ylabel("y (mm)", fontsize=8)
    ax.set_zlabel("z (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.colorbar(sc, ax=ax, shrink=0.6, label="to plane (mm)")
    ax.set_title("Corners in base with the TLS plane", fontsize=10)
    return png_data_uri(fig)


def plot_plane_histogram(by_method: dict[str, Array]) -> str:
    """Histogram of signed point-to-plane distances, per method."""
    fig = new_figure(5.0, 3.2)
    ax = fig.add_subplot()
    allv = np.concatenate([v for v in by_method.values()])
    bins = np.linspace(allv.min(), allv.max(), 21) if np.ptp(allv) > 0 else 10
    for i, (method, d) in enumerate(by_method.items()):
        ax.hist(d, bins=bins, histtype="step" if i else "stepfilled", lw=1.5,
                alpha=1.0 if i else 0.5, label=method)
    ax.set_xlabel("signed distance to the TLS plane (mm)")
    ax.set_ylabel("corners")
    ax.set_title("Point-to-plane distances", fontsize=10)
    ax.legend(fontsize=8)
    return png_data_uri(fig)


def plot_residual_bars(residuals: Sequence[StationResidual]) -> str:
    """Per-station RMS: predicted from the encoders and X, beside PnP's own fit."""
    fig = new_figure(7.0, 3.0)
    ax = fig.add_subplot()
    x = np.arange(len(residuals))
    ax.bar(x - 0.2, [r.rms_px for r in residuals], 0.4, label="predicted from encoders and X")
    ax.bar(x + 0.2, [r.pnp_rms_px if r.pnp_rms_px is not None else 0.0 for r in residuals],
           0.4, label="PnP fit of the station")
    ax.set_xticks(x, [f"g{r.group}s{r.station}" for r in residuals],
                  rotation=60 if len(residuals) > 12 else 0, fontsize=8)
    ax.set_ylabel("RMS (px)")
    ax.set_title("Reprojection RMS per station", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return png_data_uri(fig)


def plot_quiver(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> str:
    """Residual vectors over the image, magnified so sub-pixel errors show."""
    fig = new_figure(5.2, 4.2)
    ax = fig.add_subplot()
    q = np.concatenate([r.q_px for r in residuals])
    d = np.concatenate([r.residual_px for r in residuals])
    w, h = image_size
    typical = float(np.percentile(np.linalg.norm(d, axis=1), 90)) or 1.0
    gain = 0.05 * w / typical
    ax.quiver(q[:, 0], q[:, 1], d[:, 0] * gain, d[:, 1] * gain, angles="xy",
              scale_units="xy", scale=1, width=0.003, color="#c62828")
    ax.add_patch(_rect(w, h))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title(f"Residual vectors x{gain:.0f} (90th pct. {typical:.3f} px)", fontsize=10)
    return png_data_uri(fig)


def _rect(w: int, h: int):
    from matplotlib.patches import Rectangle

    return Rectangle((-0.5, -0.5), w, h, fill=False, ec="0.3", lw=1)


def coverage(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> Array:
    """(rows, cols) counts of corners per cell of :data:`COVERAGE_CELLS` over the image."""
    q = np.concatenate([r.q_px for r in residuals])
    w, h = image_size
    counts, _, _ = np.histogram2d(q[:, 1], q[:, 0], bins=(COVERAGE_CELLS[1], COVERAGE_CELLS[0]),
                                  range=((-0.5, h - 0.5), (-0.5, w - 0.5)))
    return counts


def plot_coverage(residuals: Sequence[StationResidual], image_size: tuple[int, int]) -> str:
    """Where in the image the corners fell: counts per cell, with the corners on top."""
    fig = new_figure(5.2, 4.2)
    ax = fig.add_subplot()
    w, h = image_size
    counts = coverage(residuals, image_size)
    im = ax.imshow(counts, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="Blues",
                   interpolation="nearest")
    q = np.concatenate([r.q_px for r in residuals])
    ax.plot(q[:, 0], q[:, 1], ".", ms=1.5, color="#333333")
    share = float(np.mean(counts > 0))
    ax.set_title(f"Corner coverage: {100 * share:.0f}% of {counts.size} cells", fontsize=10)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.colorbar(im, ax=ax, shrink=0.7, label="corners per cell")
    return png_data_uri(fig)


# ---------------------------------------------------------------------------------------------
# HTML

CSS = """
:root { --ok: #1a7f37; --warn: #9a6700; --bad: #c62828; --rule: #d0d7de; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Liberation Sans", Arial, Helvetica, sans-serif;
       color: #1f2328; max-width: 1100px; margin: 0 auto; padding: 16px 24px;
       line-height: 1.4; font-size: 14px; }
h1 { font-size: 22px; margin: 0 0 4px; }
h2 { font-size: 18px; border-bottom: 2px solid var(--rule); padding-bottom: 3px;
     margin-top: 28px; }
h3 { font-size: 15px; margin: 16px 0 6px; }
table { border-collapse: collapse; margin: 6px 0 10px; font-size: 13px; }
th, td { border: 1px solid var(--rule); padding: 3px 7px; text-align: right; }
th { background: #f6f8fa; }
td.l, th.l { text-align: left; }
code, .mono { font-family: "DejaVu Sans Mono", "Liberation Mono", monospace; font-size: 12.5px; }
.kept { color: var(--ok); font-weight: bold; }
.dropped, .failed { color: var(--bad); font-weight: bold; }
.verdict { padding: 8px 12px; border-left: 6px solid; margin: 10px 0; font-weight: bold; }
.verdict.ok, .advice.ok { border-color: var(--ok); background: #eef8f0; }
.verdict.warn, .advice.warn { border-color: var(--warn); background: #fff8e5; }
.verdict.bad, .advice.bad { border-color: var(--bad); background: #fdeeee; }
.advice { padding: 6px 12px; border-left: 6px solid; margin: 6px 0; }
.figs { display: flex; flex-wrap: wrap; gap: 12px; align-items: flex-start; }
.figs img, img.wide { max-width: 100%; height: auto; border: 1px solid var(--rule); }
.figs img { max-width: calc(50% - 6px); }
td.mono { white-space: nowrap; }
.facts td { text-align: left; }
.note { color: #59636e; font-size: 12.5px; }
nav { font-size: 13px; margin: 4px 0 10px; color: #59636e; }
@page { size: A4; margin: 14mm; }
@media print {
  body { max-width: none; padding: 0; font-size: 11px; }
  nav { display: none; }
  h2 { break-after: avoid; }
  table, img, .advice, .verdict { break-inside: avoid; }
  .verdict, .advice, th { -webkit-print-color-adjust: exact; print-color-adjust: exact; }
}
"""


def esc(text: object) -> str:
    return html.escape(str(text))


def fmt(v: float | None, digits: int = 4) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def html_table(head: Sequence[str] | None, rows: Sequence[Sequence[object]], left: int = 1,
           left_also: Sequence[int] = ()) -> str:
    """An HTML table; the first ``left`` columns and those in ``left_also`` are left-aligned.
    Cells are escaped unless they are already markup (:class:`Markup`); a :class:`Markup`
    with ``colspan`` spans that many columns, left-aligned (for a failure's message).
    ``head`` None leaves out the header row."""
    def cell(tag: str, i: int, v: object) -> str:
        if isinstance(v, Markup) and v.colspan > 1:
            return f'<{tag} class="l" colspan="{v.colspan}">{v.markup}</{tag}>'
        cls = ' class="l"' if i < left or i in left_also else ""
        body = v.markup if isinstance(v, Markup) else esc(v)
        return f"<{tag}{cls}>{body}</{tag}>"
    out = ["<table>" + ("" if head is None else "<thead><tr>" +
                        "".join(cell("th", i, h) for i, h in enumerate(head)) + "</tr></thead>")
           + "<tbody>"]
    out += ["<tr>" + "".join(cell("td", i, v) for i, v in enumerate(r)) + "</tr>" for r in rows]
    return "\n".join(out) + "</tbody></table>"


@dataclass(frozen=True)
class Markup:
    markup: str
    colspan: int = 1


def img_tag(uri: str, alt: str, cls: str = "") -> str:
    c = f' class="{cls}"' if cls else ""
    return f'<img{c} src="{uri}" alt="{esc(alt)}">'


def _rpy_deg(R: Array) -> Array:
    from scipy.spatial.transform import Rotation

    # The same convention as the terminal summary (mmv.summary.format_pose).
    return Rotation.from_matrix(R).as_euler("xyz", degrees=True)


def _pose_block(oc: MethodOutcome) -> str:
    X = oc.X
    axis, angle = axis_angle_from_matrix(X[:3, :3])
    rows = [[Markup("<code>" + " ".join(f"{v:+.6f}" for v in X[i, :3]) + "</code>")]
            for i in range(3)]
    mat = html_table(["R (rows)"], rows)
    sr = oc.sigma_rotation_deg
    st = oc.sigma_translation_mm
    vals = [
        ["translation t (mm)", "  ".join(f"{v:+.3f}" for v in X[:3, 3]),
         "-" if st is None else "  ".join(f"{v:.3f}" for v in st)],
        ["axis (unit)", "  ".join(f"{v:+.5f}" for v in axis), ""],
        ["angle (deg)", f"{np.degrees(angle):.4f}", ""],
        ["roll/pitch/yaw, xyz (deg)", "  ".join(f"{v:+.4f}" for v in _rpy_deg(X[:3, :3])),
         "-" if sr is None else "  ".join(f"{v:.4f}" for v in sr) + " (per axis)"],
    ]
    return mat + html_table(["", "value", "1 sigma"], vals)


def _section(n: int, body: list[str]) -> str:
    title = SECTION_TITLES[n - 1]
    return f'<section id="{title.lower()}"><h2>{n}. {title}</h2>\n' + "\n".join(body) + \
        "</section>"


def _camera_fact(camera: CameraModel | None, source: str) -> str:
    if camera is None:
        return "none given (board poses only)"
    (w, h), K = camera.image_size, camera.K
    return (f"{w}x{h} px, fx {K[0, 0]:.1f}, fy {K[1, 1]:.1f}, cx {K[0, 2]:.1f}, "
            f"cy {K[1, 2]:.1f} px, dist [{', '.join(f'{v:+.4g}' for v in camera.dist)}] "
            f"({source})")


def _summary(d: ReportData) -> str:
    ds = d.dataset
    oc = d.chosen
    level, line = d.verdict
    body = [f'<div class="verdict {level}">{esc(line)}</div>']
    if oc.ok:
        body.append(f"<h3>Hand-eye X = T_{ds.hand_eye_frames[0]}_cam by {esc(oc.method)} "
                    "(groups "
                    f"{esc(', '.join(map(str, oc.used_groups)) or '-')})</h3>")
        body.append(_pose_block(oc))
        if oc.sigma_rotation_deg is None:
            body.append('<p class="note">1 sigma: not known for this method (the joint '
                        'refinement reports it).</p>')
    n_st = sum(len(g) for g in ds.groups)
    n_img = sum(s.image is not None for g in ds.groups + ds.measure for s in g)
    found = sum(o.T_cam_board is not None for g in d.observations for o in g)
    facts = [
        ["dataset", str(ds.root)],
        ["camera", _camera_fact(d.camera, d.camera_source)],
        ["board", f"{ds.board.describe()}, "
                  f"{fmt(d.board_distance_mm / 1000, 2)} m from the camera (median)"],
        ["screening delta", f"{ds.precision_deg:g} deg (interval theta_A +- "
                            f"{2 * ds.precision_deg:.4f} deg)"],
        ["groups", f"{len(ds.groups)} ({n_st} stations; board found in {found})"],
        ["measure triples", str(len(ds.measure))],
        ["images", str(n_img)],
        ["truth.json", "yes" if d.X_true is not None else "no"],
    ]
    body.append("<h3>Dataset</h3>" + html_table(None, facts, left=2).replace(
        "<table>", '<table class="facts">', 1))
    refused = rejected_views(d.observations)
    if refused:
        body.append(f"<h3>Views not used ({len(refused)})</h3>" + html_table(
            ["station", "image", "why"], [[v.where, v.image or "-", v.reason] for v in refused],
            left_also=(1, 2)))
    return _section(1, body)


def _screening(d: ReportData) -> str:
    delta = d.dataset.precision_deg
    n_m = max(len(v.theta_A_deg) for v in d.verdicts)
    head = ["group"] + [f"theta_A{k + 1}" for k in range(n_m)] + \
        [f"theta_B{k + 1}" for k in range(n_m)] + [f"interval {k + 1}" for k in range(n_m)] + \
        ["verdict", "why"]
    rows = []
    for v in d.verdicts:
        a = [fmt(v.theta_A_deg[k]) if k < len(v.theta_A_deg) else "" for k in range(n_m)]
        b = [fmt(v.theta_B_deg[k]) if v.theta_B_deg and k < len(v.theta_B_deg) else "-"
             for k in range(n_m)]
        iv = [f"({v.interval_deg[k][0]:.4f}, {v.interval_deg[k][1]:.4f})"
              if k < len(v.interval_deg) else "-" for k in range(n_m)]
        cls = "kept" if v.kept else "dropped"
        rows.append([v.index] + a + b + iv +
                    [Markup(f'<span class="{cls}">{cls}</span>'), v.reason])
    kept = sum(v.kept for v in d.verdicts)
    body = [f"<p>Paper Table 1: a group is kept when both camera angles theta_B lie in the open "
            f"intervals theta_A +- 2 delta (delta = {delta:g} deg). {kept} of "
            f"{len(d.verdicts)} groups are kept. Angles in degrees.</p>",
            html_table(head, rows, left_also=(len(head) - 1,)).replace("<td>", '<td class="mono">'),
            img_tag(plot_screening(d.verdicts, delta), "theta_B minus theta_A per motion", "wide")]
    return _section(2, body)


def _methods(d: ReportData) -> str:
    ref = d.chosen
    head = ["method", "groups", "t_x", "t_y", "t_z", "roll", "pitch", "yaw",
            f"vs {ref.method}: rot (deg)", "trans (mm)"]
    if d.X_true is not None:
        head += ["vs truth: rot (deg)", "trans (mm)"]
    loo = d.leave_one_out
    if loo:
        head.append("held-out (px)")
    rows = []
    for oc in d.outcomes:
        if not oc.ok:
            rows.append([Markup(f"{esc(oc.method)} <span class=\"failed\">failed</span>"),
                         Markup(f'<span class="note">{esc(oc.failure)}</span>',
                                len(head) - 1)])
            continue
        rpy = _rpy_deg(oc.X[:3, :3])
        row = [oc.method + (" (chosen)" if oc is ref else ""),
               ", ".join(map(str, oc.used_groups)) or "-"]
        row += [f"{v:+.3f}" for v in oc.X[:3, 3]] + [f"{v:+.4f}" for v in rpy]
        if ref.ok:
            row += [fmt(np.degrees(rotation_error_rad(oc.X[:3, :3], ref.X[:3, :3]))),
                    fmt(float(np.linalg.norm(oc.X[:3, 3] - ref.X[:3, 3])), 3)]
        else:
            row += ["-", "-"]
        if d.X_true is not None:
            row += [fmt(np.degrees(rotation_error_rad(oc.X[:3, :3], d.X_true[:3, :3]))),
                    fmt(float(np.linalg.norm(oc.X[:3, 3] - d.X_true[:3, 3])), 3)]
        if loo:
            row.append(fmt(loo[oc.method].rms_px, 3) if oc.method in loo else "-")
        rows.append(row)
    body = ["<p>Every method on the same detected corners. t in mm, roll/pitch/yaw (xyz) in "
            "degrees; the differences are the rotation angle between the two X and the "
            "distance between their translations." +
            (" Errors against <code>truth.json</code> (the simulator's true X)." if
             d.X_true is not None else " No <code>truth.json</code>: no errors against "
             "truth.") + "</p>", html_table(head, rows)]
    if loo:
        body += _leave_one_out_table(loo)
    return _section(3, body)


def _leave_one_out_table(loo: dict) -> list[str]:
    """Per method and station: the station's corners predicted by X solved without it."""
    first = next(iter(loo.values()))
    head = ["method"] + [f"g{h.group} s{h.station}" for h in first.stations] + ["all"]
    rows = [[m] + [fmt(h.prediction_rms_px, 2) for h in r.stations] + [fmt(r.rms_px, 3)]
            for m, r in loo.items()]
    return ["<h3>Leave-one-station-out prediction</h3><p>Where no truth exists, how well each "
            "method predicts a view it was not given: X solved without station j, the board "
            "pose from the other stations, station j's corners predicted from its robot pose; "
            "RMS in pixels (lower is better).</p>",
            html_table(head, rows).replace("<td>", '<td class="mono">')]


def _measurement(d: ReportData) -> str:
    if not d.dataset.measure:
        return _section(4, ["<p>The dataset has no measure triples: nothing to triangulate. "
                            "Capture a triple (or simulate with <code>--measure 1</code>) to "
                            "check X on a board of known geometry.</p>"])
    head = ["method", "triple", "M_max", "M_mean", "D_max", "D_mean"]
    has_truth = any(np.isfinite(m.truth_rms_mm) for m in d.measurements)
    if has_truth:
        head.append("vs truth RMS")
    rows = []
    for m in d.measurements:
        if m.measurement is None:
            rows.append([m.method, m.triple if m.triple >= 0 else "-",
                         Markup(f'<span class="failed">failed</span> '
                                f'<span class="note">{esc(m.failure)}</span>', len(head) - 2)])
            continue
        bm = m.measurement.metrics
        row = [m.method, m.triple] + [fmt(v, 3) for v in (bm.M_max_mm, bm.M_mean_mm,
                                                         bm.D_max_mm, bm.D_mean_mm)]
        if has_truth:
            row.append(fmt(m.truth_rms_mm, 3))
        rows.append(row)
    body = [f"<p>Paper Table 2: the triple's corners triangulated from its views with each "
            f"method's X (mm). M: largest deviation of a corner's neighbour distances from the "
            f"{d.dataset.board.square_mm:g} mm square (in-plane); D: distance to the "
            f"total-least-squares plane (out-of-plane). The paper reports with BM, 36 corners at "
            f"~0.7 m: M_max 2.7-3.8, M_mean 0.41-0.58, D_max 2.2-2.5, D_mean 0.35-0.44 mm.</p>",
            html_table(head, rows, left=1)]
    chosen = [m for m in d.measurements if m.method == d.chosen.method and m.measurement]
    if chosen:
        by_method = {}
        for m in d.measurements:
            if m.measurement is not None:
                by_method.setdefault(m.method, []).append(
                    m.measurement.metrics.plane_distance_mm)
        by_method = {k: np.concatenate(v)[~np.isnan(np.concatenate(v))]
                     for k, v in by_method.items()}
        # The chosen method first, so its histogram is the filled one, and only a few more:
        # beyond four the outlines hide each other.
        by_method = dict([(d.chosen.method, by_method.pop(d.chosen.method)),
                          *list(by_method.items())[:HISTOGRAM_METHODS - 1]])
        body.append('<div class="figs">' +
                    img_tag(plot_board_3d(chosen[0].measurement, d.dataset.board.square_mm),
                         "triangulated corners with the fitted plane") +
                    img_tag(plot_plane_histogram(by_method), "point-to-plane distances") +
                    "</div>")
        body.append(f'<p class="note">3-D plot: triple {chosen[0].triple} with '
                    f"{esc(d.chosen.method)}.</p>")
    return _section(4, body)


def _residuals(d: ReportData) -> str:
    if not d.residuals:
        return _section(5, ["<p>No residuals: the chosen method gave no result.</p>"])
    rms = np.array([r.rms_px for r in d.residuals])
    detected = all(r.detected for r in d.residuals)
    share = float(np.mean(coverage(d.residuals, d.camera.image_size) > 0))
    body = [f"<p>Each station's corners predicted from its encoder reading, X "
            f"({esc(d.chosen.method)}) and the board pose in base averaged over all stations, "
            f"against the corners {'detected' if detected else 'of the recorded board poses'}. "
            f"RMS over stations: median {np.median(rms):.3f} px, worst {rms.max():.3f} px; "
            f"corners cover {100 * share:.0f}% of the image.</p>",
            img_tag(plot_residual_bars(d.residuals), "reprojection RMS per station", "wide"),
            '<div class="figs">' +
            img_tag(plot_quiver(d.residuals, d.camera.image_size), "residual vectors") +
            img_tag(plot_coverage(d.residuals, d.camera.image_size), "coverage map") + "</div>"]
    return _section(5, body)


def _advice(d: ReportData) -> str:
    body = ["<p>From the paper's section 2: the hand-eye error caused by the platform's angle "
            "errors grows with the board's distance and falls as the rotation angle grows.</p>"]
    body += [f'<div class="advice {a.level}"><b>{esc(a.topic)}.</b> {esc(a.text)}</div>'
             for a in d.advice]
    return _section(6, body)


def render_report(d: ReportData) -> str:
    """The HTML page of :class:`ReportData`: self-contained, no request of any kind."""
    total = d.timings_s.get("total", 0.0)
    nav = " | ".join(f'<a href="#{t.lower()}">{t}</a>' for t in SECTION_TITLES)
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>mmv report: {esc(d.dataset.root.name)}</title>",
        f"<style>{CSS}</style></head><body>",
        f"<h1>Hand-eye calibration report: {esc(d.dataset.root.name)}</h1>",
        f'<p class="note">mmv report, {time.strftime("%Y-%m-%d %H:%M")}; built in '
        f"{total:.1f} s.</p>",
        f"<nav>{nav}</nav>",
        _summary(d), _screening(d), _methods(d), _measurement(d), _residuals(d), _advice(d),
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def build_report(dataset_dir: Path, calibration_path: Path | None = None,
                 methods: Sequence[str] | None = None, *, detector: str = "sb",
                 workers: int = 2) -> str:
    """The report page of a dataset (see :func:`collect_report` for the parameters)."""
    return render_report(collect_report(dataset_dir, calibration_path, methods,
                                        detector=detector, workers=workers))
