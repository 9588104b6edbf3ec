"""The records every hand-eye method returns, in one module that imports no solver: the
groups as poses (:class:`GroupPoses`), the paper's screening verdicts (:class:`GroupVerdict`),
the estimate of any method (:class:`HandEyeResult`) and the refinement's whole answer
(:class:`RefineResult`). Conventions: ``docs/conventions.md``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.stations import Rejection

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GroupPoses:
    """The stations of one group as poses.

    Attributes
    ----------
    index : the group's position in the dataset.
    T_base_end : per station (4, 4), from the encoders (or the robot).
    T_cam_board : per station (4, 4), from the images; None when any detection failed.
    precision_rad : the screening's delta: encoder resolution, or the robot's rotation precision.
    failure : why the group has no camera poses ("" when it has).
    found : per station, the board pose where the board was found and None where it was not;
        empty when it was found everywhere (``T_cam_board`` then holds them all). Methods
        that take absolute poses (OpenCV's) use these; motions need the whole group.
    """

    index: int
    T_base_end: tuple[Array, ...]
    T_cam_board: tuple[Array, ...] | None
    precision_rad: float
    failure: str = ""
    found: tuple[Array | None, ...] = ()

    @property
    def usable(self) -> bool:
        """Whether the board was found at every station of the group."""
        return self.T_cam_board is not None

    def found_stations(self) -> list[tuple[int, Array, Array]]:
        """(station, T_base_end, T_cam_board) of every station with the board found."""
        boards = self.T_cam_board if self.T_cam_board is not None else self.found
        return [(k, T_be, T_cb) for k, (T_be, T_cb) in enumerate(zip(self.T_base_end, boards))
                if T_cb is not None]


@dataclass(frozen=True)
class Motion:
    """One motion between consecutive stations: ``A @ X = X @ B`` (paper eq. 2)."""

    A: Array  # (4, 4) T_end(k-1)_end(k), from the encoders
    B: Array  # (4, 4) T_cam(k-1)_cam(k), from the images


@dataclass(frozen=True)
class GroupVerdict:
    """The screening of one group (paper Table 1), angles in degrees."""

    index: int
    kept: bool
    theta_A_deg: tuple[float, ...]
    theta_B_deg: tuple[float, ...] | None
    interval_deg: tuple[tuple[float, float], ...]
    reason: str


@dataclass(frozen=True)
class HandEyeResult:
    """A hand-eye estimate of any method: ``X = T_end_cam`` (4, 4), the method, the groups it
    used, the paper's screening verdicts, and where the method gives them X's covariance
    ((6, 6): rotation vector in rad, left perturbation, then translation in mm) and the
    refinement's whole result."""

    method: str
    X: Array
    used_groups: tuple[int, ...]
    verdicts: tuple[GroupVerdict, ...]
    covariance: Array | None = None
    refinement: RefineResult | None = None


@dataclass(frozen=True)
class StationFit:
    """One used station at the solution.

    residual_rms_px : RMS over its corners of the reprojection error, pixels.
    angles_rad : (2,) corrected pitch and yaw (None for end_pose stations).
    T_base_end : (4, 4) corrected end pose.
    """

    group: int
    station: int
    residual_rms_px: float
    angles_rad: Array | None
    T_base_end: Array


@dataclass(frozen=True)
class RobotNoise:
    """The robot's pose noise as the refinement estimated it (end-pose stations), 1 sigma per
    axis, with the spread of each estimate and the platform figures it started from.

    ``field_rotation_deg`` and ``field_translation_mm`` are the levels of the pose-correlated
    error field where it was modelled (:mod:`mmv.calibration.map_problem`): 1 sigma per
    entry, that is, per axis at the workspace's RMS radius from its centre; None where not.
    """

    rotation_deg: float
    translation_mm: float
    rotation_spread_deg: float
    translation_spread_mm: float
    start_rotation_deg: float
    start_translation_mm: float
    field_rotation_deg: float | None = None
    field_translation_mm: float | None = None


@dataclass(frozen=True)
class JointMisfit:
    """How well the ideal pan/tilt head explains the stations: the refinement's corrections
    of the joint readings against their prior.

    Under the model (axes that meet at right angles, exact encoder scales, no backlash, the
    readings off by their quantisation) the whitened corrections ``r`` of the ``n`` reading
    rows have ``E[sum r^2] = n - sum h`` (h their leverage). ``ratio`` is ``sum r^2`` over that
    expectation, ``p`` its chi-square tail on ``dof = n - sum h``: a head whose axes are off
    leaves corrections the images ask for and the encoders cannot explain.
    """

    ratio: float
    dof: float
    p: float


@dataclass(frozen=True)
class RefineResult:
    """The joint refinement's answer.

    Attributes
    ----------
    X : (4, 4) ``T_end_cam``.
    T_base_board : (4, 4).
    covariance : (6, 6) of X: [omega (rad, left perturbation, end frame), t (mm)], the
        reported one: ``model_covariance`` times ``inflation``.
    sigma_rotation_deg, sigma_translation_mm : (3,) each, 1 sigma per axis of ``covariance``.
    corner_sigma_px : the corner noise estimated from the residuals,
        ``sqrt(sum r^2 / (N - trace H))`` with H the hat matrix of the corner rows.
    stations : every used station at the solution.
    start_method : the linear solution the refinement started from (bm, lm or park).
    rejections : every group and station left out, with its reason.
    cost : final robust MAP cost, :func:`map_cost` at the solution and ``corner_sigma_px``.
    robot_noise : the estimated pose noise of end-pose stations (None for pan/tilt stations).
    """

    X: Array
    T_base_board: Array
    covariance: Array
    sigma_rotation_deg: Array
    sigma_translation_mm: Array
    corner_sigma_px: float
    stations: tuple[StationFit, ...]
    start_method: str
    rejections: tuple[Rejection, ...]
    cost: float
    robot_noise: RobotNoise | None = None
    # The Gauss-Newton normal matrix's ``inv(J^T J)`` at the solution, residuals whitened by
    # the estimated noise levels (the X block of the full inverse: marginal over the board
    # and the station poses), and the factor the stations' scatter widened it by
    # (:func:`station_jackknife`; 1: the noise model explains them).
    model_covariance: Array | None = None
    inflation: float = 1.0
    # Pan/tilt stations: whether the ideal head explains the joint corrections.
    joint_misfit: JointMisfit | None = None

    @property
    def used_groups(self) -> tuple[int, ...]:
        """The groups with a station in the solution, in order."""
        return tuple(sorted({s.group for s in self.stations}))
