"""The evaluation report: one self-contained HTML page that says whether to trust a calibration.

``mmv report`` (issue 6). The corners are detected once; every available method then solves the
same groups, and, when the dataset has ``measure`` triples, each result triangulates them
(docs/method.md, "Measuring"). The page follows the issue's order: summary, screening (paper Table
1), methods side by side, measurement (paper Table 2), residuals, and advice from the paper's
section 2. Frames and units: ``docs/conventions.md``.

This module collects (:func:`collect_report`); the rest is in its own modules:
:mod:`~mmv.eval.report_residuals` (the corners predicted from the encoders and X),
:mod:`~mmv.eval.report_measure` (the triples), :mod:`~mmv.eval.report_advice` (advice and
verdict), :mod:`~mmv.eval.report_figures` (the figures, inline SVG so the page opens offline
and asks nothing of any network or file; drawn when the page is rendered),
:mod:`~mmv.eval.report_page` with ``templates/report.html.j2`` (the page), and
:mod:`~mmv.eval.pdf` (printing it).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.corners import DEFAULT_DETECTOR
from mmv.calibration.handeye import GroupVerdict, screen_group
from mmv.calibration.methods import METHOD_NAMES as METHODS
from mmv.dataset import Dataset, load_dataset
from mmv.errors import InputError, MmvError
from mmv.eval.report_advice import Advice, advise, verdict
from mmv.eval.report_measure import MeasureOutcome, measure_methods
from mmv.eval.report_page import render_report
from mmv.eval.report_residuals import (
    StationResidual,
    board_geometry,
    board_pose_in_base,
    station_residuals,
)
from mmv.results import Calibration, Truth, load_calibration, load_truth
from mmv.session import Session, preload

Array = NDArray[np.float64]

# The order a result is chosen in when --methods does not say: the registry's.
PREFERENCE = METHODS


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
        """Whether the method gave an X."""
        return self.X is not None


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


def _truth(dataset: Dataset) -> Truth | None:
    path = dataset.root / "truth.json"
    return load_truth(path) if path.is_file() else None


def collect_report(dataset_dir: Path, calibration_path: Path | None = None,
                   methods: Sequence[str] | None = None, *, detector: str = DEFAULT_DETECTOR,
                   workers: int = 2) -> ReportData:
    """Detect once, solve with every method, measure with each, and derive the advice.

    Parameters
    ----------
    dataset_dir : folder with ``dataset.json`` (and ``truth.json`` when simulated).
    calibration_path : a ``calibration.json`` to report on; its X is the chosen result and its
        camera is used. Without it the first method of ``methods`` that succeeds is chosen.
    methods : registry names (``mmv.calibration.methods``); default all, in its order.
    detector, workers : as for ``mmv calibrate``.
    """
    methods = default_methods() if methods is None else check_methods(methods)
    dataset = load_dataset(Path(dataset_dir))
    if not dataset.groups:
        raise InputError(f"{dataset.root / 'dataset.json'}: groups: the dataset has no "
                         "calibration groups to report on")
    return _collect(dataset, calibration_path, methods, detector, workers)


def _collect(dataset: Dataset, calibration_path: Path | None, methods: Sequence[str],
             detector: str, workers: int) -> ReportData:
    """:func:`collect_report` on a checked dataset."""
    from mmv.measure import check_camera
    from mmv.pipeline import Timings, observe, resolve_camera

    t_start = time.perf_counter()
    # The refinement (with scipy.optimize for robot stations' noise levels), loaded while the
    # corners are found.
    robot = any(s.end_pose is not None for g in dataset.groups for s in g)
    preload("mmv.calibration.refine", *(("scipy.optimize",) if robot else ()))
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
    session = Session(dataset, camera, None, observations, timings)
    verdicts = tuple(screen_group(g) for g in session.groups)

    p_board = dataset.board.corners_mm()

    def predict(oc: MethodOutcome) -> tuple[Array | None, list[StationResidual]]:
        T_base_board = board_pose_in_base(observations, oc.X) if oc.ok else None
        if T_base_board is None or camera is None:
            return T_base_board, []
        return T_base_board, station_residuals(observations, oc.X, T_base_board, camera,
                                               p_board)

    chosen = None if calibration is None else _file_outcome(calibration)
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

    truth = _truth(dataset)
    X_true = truth.X if truth else None
    truth_corners = truth.corners_base_mm if truth else None

    measurements: list[MeasureOutcome] = []
    if dataset.measure:
        t0 = time.perf_counter()
        measurements = measure_methods(outcomes, chosen.method, dataset, camera, timings,
                                       detector, workers, truth_corners)
        timings.add("measurement (all methods)", time.perf_counter() - t0)

    distance_mm, fill = board_geometry(observations, dataset, camera)
    advice = advise(dataset, camera, verdicts, distance_mm, fill, residuals)
    loo = {}
    if any(s.end_pose is not None for g in dataset.groups for s in g) and \
            any(o.q_px is not None for g in observations for o in g):
        t0 = time.perf_counter()
        loo = leave_one_out_all(outcomes, session)
        timings.add("leave-one-out (all methods)", time.perf_counter() - t0)
    line = verdict(chosen, outcomes, residuals, X_true, len(verdicts), loo)
    timings.add("total", time.perf_counter() - t_start)
    return ReportData(dataset, camera, source, observations, verdicts, tuple(outcomes), chosen,
                      X_true, tuple(measurements), tuple(residuals), T_base_board, distance_mm,
                      fill, tuple(advice), line, dict(timings.steps), loo)


def leave_one_out_all(outcomes: Sequence[MethodOutcome], session: Session) -> dict:
    """Leave-one-station-out prediction of every method that gave a result (not a file's)."""
    return {oc.method: session.leave_one_out(oc.method)
            for oc in outcomes if oc.ok and oc.method in METHODS}


def _file_outcome(calibration: Calibration) -> MethodOutcome:
    """A calibration file's result; its 1 sigma is ``hand_eye_sigma``, as
    ``mmv.results.refinement_json`` writes it (only refine gives one)."""
    return MethodOutcome(f"{calibration.method} (file)", calibration.X,
                         calibration.used_groups, calibration.sigma_rotation_deg,
                         calibration.sigma_translation_mm, "", 0.0)


def build_report(dataset_dir: Path, calibration_path: Path | None = None,
                 methods: Sequence[str] | None = None, *, detector: str = DEFAULT_DETECTOR,
                 workers: int = 2) -> str:
    """The report page of a dataset (see :func:`collect_report` for the parameters)."""
    return render_report(collect_report(dataset_dir, calibration_path, methods,
                                        detector=detector, workers=workers))
