"""The evaluation report: one self-contained HTML page that says whether to trust a calibration.

``mmv report``. The corners are detected once; every available method then solves the
same groups, and, when the dataset has ``measure`` triples, each result triangulates them
(docs/method.md, "Measuring"). The page follows the issue's order: summary, screening (paper Table
1), methods side by side, measurement (paper Table 2), residuals, and advice from the paper's
section 2. Frames and units: ``docs/conventions.md``.

This module collects (:func:`collect_report`) the records of :mod:`~mmv.eval.report_data`;
the rest is in its own modules: :mod:`~mmv.eval.report_residuals` (the corners predicted from
the encoders and X), :mod:`~mmv.eval.report_measure` (the triples),
:mod:`~mmv.eval.report_advice` (advice and verdict), :mod:`~mmv.eval.report_figures` (the
figures, inline SVG so the page opens offline and asks nothing of any network or file; drawn
when the page is rendered), :mod:`~mmv.eval.report_page` with ``templates/report.html.j2``
(the page), and :mod:`~mmv.eval.pdf` (printing it).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.checks import INPUT_TOLERANCE, orthonormality_error
from mmv.calibration.consistency import diagnose_pan_tilt_hand_eye
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.geometry import invert, project_to_so3, rotation_angle
from mmv.calibration.handeye import screen_group
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.errors import InputError, MmvError
from mmv.eval.report_advice import advise, verdict
from mmv.eval.report_data import (
    Advice,
    MeasureOutcome,
    MethodOutcome,
    MotionCheck,
    ReportData,
    StationResidual,
    uses_end_poses,
)
from mmv.eval.report_measure import measure_methods
from mmv.eval.report_page import render_report
from mmv.eval.report_residuals import (
    board_distances_mm,
    board_geometry,
    board_pose_in_base,
    station_residuals,
)
from mmv.formats.calibration_file import Calibration, load_calibration, read_calibration_fit
from mmv.formats.dataset import Dataset, load_dataset, with_chain
from mmv.formats.records import pose_from_json
from mmv.formats.truth import Truth, load_truth
from mmv.session import Session, preload

Array = NDArray[np.float64]

# The order a result is chosen in when --methods does not say: the registry's.
PREFERENCE = METHODS


def check_motions(observations: tuple, precision_deg: float) -> tuple[MotionCheck, ...]:
    """Every motion between consecutive stations of each group, in dataset order.

    The angles are those of :func:`mmv.calibration.handeye.screen_group` (the rotation of
    ``inv(T_view[k-1]) T_view[k]`` and of ``T_cam_board[k-1] inv(T_cam_board[k])``), but a
    motion keeps its camera angle when a view elsewhere in its group was refused: an arm's
    group of many stations then still shows every motion it has.
    """
    out = []
    for gi, group in enumerate(observations):
        for k in range(1, len(group)):
            o0, o1 = group[k - 1], group[k]
            a = float(np.degrees(rotation_angle((invert(o0.T_base_end) @ o1.T_base_end)[:3, :3])))
            interval = (a - 2 * precision_deg, a + 2 * precision_deg)
            views = (o0.T_cam_board is not None, o1.T_cam_board is not None)
            lost = [f"station {si}: {o.failure or 'no board pose'}"
                    for si, o, used in ((k - 1, o0, views[0]), (k, o1, views[1])) if not used]
            if lost:
                out.append(MotionCheck(gi, (k - 1, k), a, float("nan"), interval, views,
                                       "; ".join(lost)))
                continue
            B = o0.T_cam_board @ invert(o1.T_cam_board)
            out.append(MotionCheck(gi, (k - 1, k), a,
                                   float(np.degrees(rotation_angle(B[:3, :3]))), interval))
    return tuple(out)


def solve_method(session: Session, method: str):
    """One method on the session's shared detections: ``(result, refinement or None)``."""
    result = session.solve(method)
    return result, result.refinement


def run_method(method: str, session: Session) -> MethodOutcome:
    """One method on the session's shared detections; a failure is recorded, not raised.

    Only the refinement gives a 1 sigma.
    """
    t0 = time.perf_counter()
    try:
        res, refinement = solve_method(session, method)
    except MmvError as e:
        return MethodOutcome(method, None, (), None, None, str(e), time.perf_counter() - t0)
    rot, tra = (None, None) if refinement is None else \
        (refinement.sigma_rotation_deg, refinement.sigma_translation_mm)
    return MethodOutcome(method, np.asarray(res.X, float), tuple(res.used_groups), rot, tra,
                         "", time.perf_counter() - t0)


def default_methods() -> tuple[str, ...]:
    """Every method of the registry, in its order (the order a result is chosen in)."""
    return METHODS


def check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    """Refuse unknown names, naming them and the known ones."""
    methods = tuple(m.strip() for m in methods if m.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"--methods: unknown method(s) {', '.join(unknown) or '(none given)'}; "
                         f"choose from {', '.join(METHODS)}")
    return methods


def read_truth(dataset: Dataset) -> tuple[Truth | None, str]:
    """The simulator's ``truth.json`` beside the dataset, and a warning when it is left out.

    The contract (docs/formats.md) promises ``hand_eye`` and nothing more: a file without
    ``format`` gives its ``hand_eye`` (and ``corners_base_mm`` where they read as (N, 3)
    numbers); one whose ``hand_eye`` is no pose is left out, with the reason. A side file
    never stops the report.
    """
    path = dataset.root / "truth.json"
    if not path.is_file():
        return None, ""
    try:
        return load_truth(path), ""
    except InputError as e:
        refused = f"{e}; the report leaves the truth out"
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None, refused
    if not isinstance(raw, dict) or "format" in raw:
        return None, refused
    hand_eye = raw.get("hand_eye")
    if not isinstance(hand_eye, dict):
        return None, f"{path}: hand_eye: missing or not an object; the report leaves the truth out"
    try:
        X = pose_from_json(hand_eye)
    except InputError as e:
        return None, f"{path}: hand_eye: {e}; the report leaves the truth out"
    R = X[:3, :3]
    if not np.isfinite(X).all() or np.linalg.det(R) <= 0 or \
            orthonormality_error(R) > INPUT_TOLERANCE:
        return None, (f"{path}: hand_eye: not a rotation and a finite translation; the report "
                      "leaves the truth out")
    X[:3, :3] = project_to_so3(R)
    corners = raw.get("corners_base_mm")
    try:
        corners = np.array(corners, float) if corners is not None else None
    except (TypeError, ValueError):
        corners = None
    if corners is not None and (corners.ndim != 2 or corners.shape[1:] != (3,)
                                or not np.isfinite(corners).all()):
        corners = None
    return Truth(X, corners), ""


def collect_report(dataset_dir: Path, calibration_path: Path | None = None,
                   methods: Sequence[str] | None = None, *, detector: str = DEFAULT_DETECTOR,
                   workers: int = 2, scene: bool = False) -> ReportData:
    """Detect once, solve with every method, measure with each, and derive the advice.

    Parameters
    ----------
    dataset_dir : folder with ``dataset.json`` (and ``truth.json`` when simulated).
    calibration_path : a ``calibration.json`` to report on; its X is the chosen result and its
        camera is used. Without it the first method of ``methods`` that succeeds is chosen.
    methods : registry names (``mmv.calibration.methods``); default all, in its order.
    detector, workers : as for ``mmv calibrate``.
    scene : also measure the measure groups' scenes with the chosen calibration
        (:func:`mmv.scene.measure_scene`).
    """
    methods = default_methods() if methods is None else check_methods(methods)
    dataset = load_dataset(Path(dataset_dir))
    if not dataset.groups:
        raise InputError(f"{dataset.root / 'dataset.json'}: groups: the dataset has no "
                         "calibration groups to report on")
    if scene and not dataset.measure:
        raise InputError(f"{dataset.root / 'dataset.json'}: --scene measures the measure "
                         "groups' views, and the dataset has none")
    return _collect(dataset, calibration_path, methods, detector, workers, scene)


def _collect(dataset: Dataset, calibration_path: Path | None, methods: Sequence[str],
             detector: str, workers: int, scene: bool = False) -> ReportData:
    """:func:`collect_report` on a checked dataset."""
    from mmv.measure import check_camera
    from mmv.pipeline import Timings, motion_findings, observe, resolve_camera

    t_start = time.perf_counter()
    # The refinement (with scipy.optimize for robot stations' noise levels), loaded while the
    # corners are found.
    robot = uses_end_poses(dataset)
    preload("mmv.calibration.refine", *(("scipy.optimize",) if robot else ()))
    timings = Timings()
    calibration = load_calibration(calibration_path) if calibration_path else None
    if calibration is not None:
        if calibration.setup != dataset.setup:
            # X of the other setup maps other frames (T_base_cam, not T_end_cam): every
            # residual and the verdict on it would be of a transform that is not this rig's.
            raise InputError(f"{calibration.path}: setup: {calibration.setup!r}, but "
                             f"{dataset.root / 'dataset.json'} is {dataset.setup!r}; report "
                             "on a calibration of this dataset's setup")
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
    session = Session(dataset, camera, None, observations, timings)
    verdicts = tuple(screen_group(g) for g in session.groups)

    p_board = dataset.board.corners_mm()

    def predict(oc: MethodOutcome, views=observations
                ) -> tuple[Array | None, list[StationResidual]]:
        T_base_board = board_pose_in_base(views, oc.X) if oc.ok else None
        if T_base_board is None or camera is None:
            return T_base_board, []
        return T_base_board, station_residuals(views, oc.X, T_base_board, camera, p_board)

    chosen = None if calibration is None else _file_outcome(calibration)
    head = None
    if calibration is not None and calibration.chain is not None:
        # The file's X belongs to its calibrated head: its views' poses go through that head.
        head = (calibration.chain, read_calibration_fit(calibration).head)
        T_base_board, residuals = predict(chosen, _through_chain(observations, dataset,
                                                                 calibration.chain))
    else:
        T_base_board, residuals = (None, []) if chosen is None else predict(chosen)
    outcomes = [] if chosen is None else [chosen]
    t0 = time.perf_counter()
    for method in methods:
        outcomes.append(run_method(method, session))
        if chosen is None and outcomes[-1].ok:
            chosen = outcomes[-1]
            T_base_board, residuals = predict(chosen)
    timings.add("solve (all methods)", time.perf_counter() - t0)
    if chosen is None:
        chosen = outcomes[0]

    truth, truth_warning = read_truth(dataset)
    X_true = truth.X if truth else None
    truth_corners = truth.corners_base_mm if truth else None

    measurements: list[MeasureOutcome] = []
    if dataset.measure:
        t0 = time.perf_counter()
        through = None if head is None else \
            (lambda obs: _through_chain(obs, dataset, head[0], "measure"))
        measurements = measure_methods(outcomes, chosen.method, dataset, camera, timings,
                                       detector, workers, truth_corners, through)
        timings.add("measurement (all methods)", time.perf_counter() - t0)

    scenes = ()
    if scene and chosen.ok:
        t0 = time.perf_counter()
        scenes = _scenes(dataset, calibration, chosen, camera, head, workers)
        timings.add("scene points", time.perf_counter() - t0)
    distance_mm, fill = board_geometry(observations, dataset, camera)
    distances_mm = board_distances_mm(observations, dataset)
    motions = check_motions(observations, dataset.precision_deg)
    # What the motions say is wrong with the inputs (units, square, transposed rotations), and
    # a pan/tilt X that a flipped encoder sign would give: the verdict's first worries.
    findings = motion_findings(observations, dataset)
    if chosen.ok and not robot and dataset.setup == "eye_in_hand":
        findings += diagnose_pan_tilt_hand_eye(chosen.X)
    advice = [Advice("bad", "Inputs", f"{f[0].upper()}{f[1:]}.") for f in findings] + \
        advise(dataset, camera, verdicts, distances_mm, fill, residuals, motions)
    loo = {}
    if robot and any(o.q_px is not None for g in observations for o in g):
        t0 = time.perf_counter()
        loo = leave_one_out_all(outcomes, session)
        timings.add("leave-one-out (all methods)", time.perf_counter() - t0)
    line = verdict(chosen, outcomes, residuals, X_true, len(verdicts), loo, findings)
    timings.add("total", time.perf_counter() - t_start)
    return ReportData(dataset, camera, source, observations, verdicts, tuple(outcomes), chosen,
                      X_true, tuple(measurements), tuple(residuals), T_base_board, distance_mm,
                      fill, tuple(advice), line, dict(timings.steps), loo, motions,
                      tuple(distances_mm), tuple(w for w in (truth_warning,) if w), head,
                      scenes)


def _scenes(dataset: Dataset, calibration: Calibration | None, chosen: MethodOutcome,
            camera, head, workers: int) -> tuple:
    """The measure groups' scene points with the chosen calibration: the file's (through
    its head), or the chosen method's X."""
    from mmv.formats.calibration_file import CalibrationFit
    from mmv.scene import measure_scene

    if calibration is not None:
        cal, fit = replace(calibration, camera=calibration.camera or camera), \
            read_calibration_fit(calibration)
        moved = with_chain(dataset, head[0]) if head is not None else dataset
    else:
        cal = Calibration(Path(chosen.method), chosen.method, chosen.X, camera, dataset.setup)
        fit, moved = CalibrationFit(), dataset
    return measure_scene(moved, cal, fit, None, workers)


def _through_chain(observations: tuple, dataset: Dataset, chain, part: str = "groups"
                   ) -> tuple:
    """``observations`` of the dataset's ``part`` (``groups`` or ``measure``) with each
    pan/tilt view's pose through the calibrated head ``chain``
    (:func:`mmv.formats.dataset.with_chain`)."""
    moved = with_chain(dataset, chain)
    return tuple(tuple(replace(o, station=s, T_base_end=moved.view_pose(s))
                       for o, s in zip(group, stations))
                 for group, stations in zip(observations, getattr(moved, part)))


def leave_one_out_all(outcomes: Sequence[MethodOutcome], session: Session) -> dict:
    """Leave-one-station-out prediction of every method that gave a result (not a file's)."""
    return {oc.method: session.leave_one_out(oc.method)
            for oc in outcomes if oc.ok and oc.method in METHODS}


def _file_outcome(calibration: Calibration) -> MethodOutcome:
    """A calibration file's result; its 1 sigma is ``hand_eye_sigma``, as
    ``mmv.formats.calibration_file.refinement_json`` writes it (only refine gives one)."""
    return MethodOutcome(f"{calibration.method} (file)", calibration.X,
                         calibration.used_groups, calibration.sigma_rotation_deg,
                         calibration.sigma_translation_mm, "", 0.0)


def build_report(dataset_dir: Path, calibration_path: Path | None = None,
                 methods: Sequence[str] | None = None, *, detector: str = DEFAULT_DETECTOR,
                 workers: int = 2) -> str:
    """The report page of a dataset (see :func:`collect_report` for the parameters)."""
    return render_report(collect_report(dataset_dir, calibration_path, methods,
                                        detector=detector, workers=workers))
