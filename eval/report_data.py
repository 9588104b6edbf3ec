"""The report's records: what ``mmv report`` found, as frozen dataclasses.

:class:`ReportData` is everything the page shows; its parts are each method's result
(:class:`MethodOutcome`), the screened motions (:class:`MotionCheck`), the measure triples
triangulated (:class:`MeasureOutcome`), the stations' residuals (:class:`StationResidual`) and
the advice (:class:`Advice`). :mod:`~mmv.eval.report` and the modules beside it that compute,
draw and lay them out import them from here, and this module imports none of those: the
report's imports run one way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.results import GroupVerdict
from mmv.formats.dataset import Dataset

Array = NDArray[np.float64]


def uses_end_poses(dataset: Dataset) -> bool:
    """Whether the stations are end poses (a robot arm) rather than pan/tilt encoder angles."""
    return any(s.end_pose is not None for g in dataset.groups for s in g)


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
class MotionCheck:
    """One motion between consecutive stations of a group, screened (paper sec. 3.1).

    Attributes
    ----------
    group : int
    stations : (int, int)
        The motion runs from the first station to the second.
    theta_A_deg : float
        The end's rotation angle, from the encoders or the robot's end poses, deg.
    theta_B_deg : float
        The camera's, from the two board poses; NaN when either view is not used.
    interval_deg : (float, float)
        The open interval ``theta_A +- 2 delta`` that ``theta_B`` should fall in, deg.
    views : (bool, bool)
        Whether each of the two stations' views is used (its board pose known).
    missing : str
        Why there is no ``theta_B`` ("" when there is).
    """

    group: int
    stations: tuple[int, int]
    theta_A_deg: float
    theta_B_deg: float
    interval_deg: tuple[float, float]
    views: tuple[bool, bool] = (True, True)
    missing: str = ""

    @property
    def inside(self) -> bool:
        """Whether ``theta_B`` lies in the interval (False without one)."""
        return bool(self.interval_deg[0] < self.theta_B_deg < self.interval_deg[1])


@dataclass(frozen=True)
class MeasureOutcome:
    """One measure triple triangulated with one method's X.

    ``truth_rms_mm`` is the RMS distance of the corners to the simulator's true corners
    (``truth.json``), NaN when there is no truth; on a symmetric board, under the corner order
    that fits best (:func:`~mmv.eval.report_measure.truth_rms_mm`).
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
    """Everything the page shows; :func:`~mmv.eval.report_page.render_report` only formats
    it."""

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
    # Every motion between consecutive stations, screened; the board's distance per view (mm).
    motions: tuple[MotionCheck, ...] = ()
    board_distances_mm: tuple[float, ...] = ()
    # What the report left out and why (a side file it could not read), for the page and stderr.
    warnings: tuple[str, ...] = ()
    # The calibration file's head (--kinematics): its chain and what was recorded of it
    # (mmv.formats.calibration_file.HeadRecord); None for the ideal head.
    head: tuple | None = None
    # --scene: per measure group, its scene points (mmv.scene.ScenePoints).
    scenes: tuple = ()

    @property
    def end_poses(self) -> bool:
        """Whether the dataset's stations are end poses (an arm) rather than encoder angles."""
        return uses_end_poses(self.dataset)
