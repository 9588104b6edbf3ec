"""The data of the joint refinement: a station's observations and the prior on its pose.

Conventions: ``docs/conventions.md``; the problem these feed: :mod:`mmv.calibration.refine`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.geometry import (
    T_base_end_from_angles,
)
from mmv.errors import InputError

Array = NDArray[np.float64]



@dataclass(frozen=True)
class CornerStation:
    """One station as the refinement sees it.

    Attributes
    ----------
    group, station : position in the dataset (group index, station index within the group).
    q_px : (M, 2) detected corners, pixels.
    p_board_mm : (M, 3) the same corners in ``board``, mm (a partly hidden board gives fewer).
    encoder_rad : (2,) pitch and yaw readings, rad; None for an ``end_pose`` station.
    end_pose : (4, 4) measured ``T_base_end`` of other robots; None for a pan/tilt station.
    T_cam_board : (4, 4) PnP pose of the board, for the screening and the linear start.
    inverted_reading : ``end_pose`` is the inverse of what the robot read (eye-to-hand: the
        view pose ``T_end_base``); the robot's noise is then carried through the inversion
        into the prior (:func:`pose_prior_whitening`).
    """

    group: int
    station: int
    q_px: Array
    p_board_mm: Array
    encoder_rad: Array | None
    end_pose: Array | None
    T_cam_board: Array
    inverted_reading: bool = False

    def __post_init__(self) -> None:
        if (self.encoder_rad is None) == (self.end_pose is None):
            raise InputError(f"group {self.group} station {self.station}: give exactly one of "
                             "encoder_rad and end_pose")
        q = np.asarray(self.q_px, float).reshape(-1, 2)
        p = np.asarray(self.p_board_mm, float).reshape(-1, 3)
        if len(q) != len(p) or len(q) < 4:
            raise InputError(f"group {self.group} station {self.station}: q_px and p_board_mm "
                             f"need the same number (>= 4) of corners, got {len(q)}, {len(p)}")
        object.__setattr__(self, "q_px", q)
        object.__setattr__(self, "p_board_mm", p)

    @cached_property
    def T_base_end(self) -> Array:
        """(4, 4) ``T_base_end`` from the readings (paper eq. 4) or the robot (computed once:
        the refinement asks for it per station many times)."""
        if self.end_pose is not None:
            return self.end_pose
        assert self.encoder_rad is not None  # __post_init__: one of the two
        return T_base_end_from_angles(*self.encoder_rad)


@dataclass(frozen=True)
class JointPrior:
    """How far a station's true pose may be from its reading (1 sigma).

    Attributes
    ----------
    angle_rad : per joint angle, ``sqrt(delta^2 / 12 + motion_precision^2)``.
    rotation_rad : per axis, for ``end_pose`` stations (the robot's rotation precision).
    translation_mm : per axis, for ``end_pose`` stations.
    screen_delta_rad : the paper's delta (encoder resolution or rotation precision), for bm.
    field_rotation_rad, field_translation_mm : for ``end_pose`` stations, the 1 sigma of each
        entry of the pose-correlated error field (:mod:`mmv.calibration.map_problem`,
        "pose-correlated error"): the error, per axis, at the workspace's RMS radius from its
        centre. 0 (the default): no field, the readings' errors independent.
    """

    angle_rad: float
    rotation_rad: float
    translation_mm: float
    screen_delta_rad: float
    field_rotation_rad: float = 0.0
    field_translation_mm: float = 0.0

    @property
    def field(self) -> bool:
        """Whether the end-pose readings carry the pose-correlated error field."""
        return self.field_rotation_rad > 0 and self.field_translation_mm > 0

    @classmethod
    def from_platform(cls, encoder_resolution_deg: float | None,
                      motion_precision_deg: float = 0.0,
                      rotation_precision_deg: float | None = None,
                      translation_precision_mm: float = 0.1) -> JointPrior:
        """The prior of docs/formats.md's ``platform`` fields (degrees in, radians kept)."""
        delta = encoder_resolution_deg if encoder_resolution_deg is not None else \
            rotation_precision_deg
        if delta is None or delta <= 0:
            raise InputError("refine needs platform.encoder_resolution_deg (or "
                             "rotation_precision_deg) > 0 for the joint-angle prior")
        angle = np.radians(np.sqrt(delta**2 / 12 + motion_precision_deg**2))
        rot = np.radians(rotation_precision_deg) if rotation_precision_deg else angle
        return cls(float(angle), float(rot), float(translation_precision_mm),
                   float(np.radians(delta)))


@dataclass(frozen=True)
class Rejection:
    """Data the refinement left out, and why. ``station`` is None for a whole group."""

    group: int
    station: int | None
    stage: str  # "screening" (before) or "residuals" (after the refinement)
    reason: str
