"""A platform's joints, estimated jointly with X and the board pose: the pan/tilt head's
own parameters, and any chain of revolute joints.

The ideal head turns pitch about ``e_x`` after yaw about ``e_y``, both axes through the
origin, its encoders exact. A real head's pitch axis misses the yaw axis by ``d`` along their
common normal and stands ``skew`` off square to it, each encoder reads ``q = s r`` with a scale
``s`` near 1, and each joint's output lags its motor by half its backlash ``b`` against the
way it last moved. As a chain (docs/formats.md, "Platform kinematics"):

    T_base_end = exp(S_yaw q_yaw) exp(S_pitch q_pitch)
    S_yaw:   axis e_y through 0
    S_pitch: axis (cos skew, sin skew, 0) through (0, 0, d)
    q = s (r + delta) - approach b / 2

with ``delta`` each reading's error (prior: the encoder's quantisation).

Any chain is fitted the same way (:func:`fit_chain`): each joint's axis turned about its two
tangents, its point moved along them, its scale, zero and backlash, as offsets from the
nominal chain. :func:`identify` finds which of them the data can determine: a gauge is a
parameter whose effect on every station's board pose X, the board pose and the parameters
kept before it already give, at any readings; held by convention at its nominal value. On the
pan/tilt head these are the yaw axis (the base frame's ``e_y`` through its origin), the pitch
axis's shift along and turn about the yaw axis, and both encoder zeros; the six others,
``d``, ``skew``, both scales and both backlashes, are :func:`fit_head`'s. Each parameter has
a prior (a datasheet's tolerance, else a weak default); one the data do not determine stays
near its prior, and is reported as held.

The fit minimises the corners' reprojection error over X, the board pose, the free
parameters and each station's reading errors (scipy's trust-region least squares with the
Jacobian's sparsity), whitened by the corner noise its residuals estimate and the priors.
Its covariance is the Gauss-Newton inverse at the solution.
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.camera import CameraModel, project
from mmv.calibration.geometry import (
    T_base_end_from_joints,
    homogeneous,
    invert,
    matrix_from_rotvec,
    rotvec_from_matrix,
)
from mmv.calibration.stations import CornerStation
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

HEAD_PARAMETERS = ("axis_offset_mm", "axis_skew_deg", "pitch_scale", "yaw_scale",
                   "pitch_backlash_deg", "yaw_backlash_deg")
# A parameter whose posterior sigma is more than this share of its prior's is held: the data
# say little of it.
HELD_SHARE = 0.5


def head_pose(head: ArrayLike, readings_rad: ArrayLike, approach: Sequence[int] = (1, 1)
              ) -> Array:
    """(4, 4) ``T_base_end`` of a head with parameters ``head`` (:data:`HEAD_PARAMETERS`) at
    the readings ``(pitch, yaw)``, rad, reached from ``approach`` = (yaw sign, pitch sign)."""
    d, skew_deg, s_pitch, s_yaw, b_pitch_deg, b_yaw_deg = np.asarray(head, float)
    pitch, yaw = np.asarray(readings_rad, float)
    q_pitch = s_pitch * pitch - approach[1] * np.radians(b_pitch_deg) / 2
    q_yaw = s_yaw * yaw - approach[0] * np.radians(b_yaw_deg) / 2
    skew = np.radians(skew_deg)
    return T_base_end_from_joints([[0.0, 1.0, 0.0], [np.cos(skew), np.sin(skew), 0.0]],
                                  [[0.0, 0.0, 0.0], [0.0, 0.0, d]], [q_yaw, q_pitch])


# Solves at most, and how far the residuals' corner noise may be from the whitening's.
NOISE_PASSES = 3
NOISE_TOLERANCE = 0.1

NOMINAL_HEAD = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0])


@dataclass(frozen=True)
class Joint:
    """One revolute joint of a chain (docs/formats.md, "Platform kinematics").

    Its angle is ``q = scale r + zero_offset_deg - approach backlash_deg / 2`` (deg) of its
    reading ``r`` and the side ``approach`` (+1, -1) it last moved from; 0 or no approach
    takes the middle of the backlash.
    """

    name: str
    reading: str  # the station field that gives r, degrees
    axis: tuple[float, float, float]  # unit direction, base frame at zero readings
    point_mm: tuple[float, float, float]  # a point on the axis, same frame
    scale: float = 1.0
    zero_offset_deg: float = 0.0
    backlash_deg: float = 0.0
    # A datasheet's 1-sigma tolerances, the fit's priors (TOLERANCES' names: axis_deg,
    # point_mm, scale, zero_offset_deg, backlash_deg); the defaults where not given.
    tolerance: tuple[tuple[str, float], ...] = ()

    def angle_rad(self, reading_deg: float, approach: int = 0) -> float:
        """The joint's angle, rad, at ``reading_deg`` reached from ``approach``."""
        return float(np.radians(self.scale * reading_deg + self.zero_offset_deg
                                - approach * self.backlash_deg / 2))


@dataclass(frozen=True)
class Chain:
    """A chain of revolute joints, base outwards: ``T_base_end = exp(S_1 q_1) ... exp(S_n
    q_n)`` (product of exponentials; the end frame is the base frame at zero angles)."""

    joints: tuple[Joint, ...]

    @property
    def readings(self) -> tuple[str, ...]:
        """The station fields the joints read, in joint order."""
        return tuple(j.reading for j in self.joints)

    def angles_rad(self, readings_deg: Sequence[float],
                   approach: Sequence[int] | None = None) -> Array:
        """(n,) the joint angles, rad, of readings in joint order."""
        if len(readings_deg) != len(self.joints):
            raise InputError(f"the chain has {len(self.joints)} joints, got "
                             f"{len(readings_deg)} readings")
        side = [0] * len(self.joints) if approach is None else list(approach)
        return np.array([j.angle_rad(r, a) for j, r, a in zip(self.joints, readings_deg, side)])

    def T_base_end(self, readings_deg: Sequence[float],
                   approach: Sequence[int] | None = None) -> Array:
        """(4, 4) the end pose at readings (deg, joint order) reached from ``approach``."""
        return T_base_end_from_joints([j.axis for j in self.joints],
                                      [j.point_mm for j in self.joints],
                                      self.angles_rad(readings_deg, approach))

    def T_base_end_many(self, readings_deg: ArrayLike, approach: ArrayLike | None = None
                        ) -> Array:
        """(S, 4, 4) the end poses at S stations' readings (S, n; deg, joint order) reached
        from ``approach`` (S, n signs; None: the middle of the backlash): the product of
        exponentials for every station at once, a joint at a time (Rodrigues' formula about
        the joint's fixed axis)."""
        r = np.asarray(readings_deg, float)
        if r.ndim != 2 or r.shape[1] != len(self.joints):
            raise InputError(f"the chain has {len(self.joints)} joints, got readings of "
                             f"shape {r.shape}")
        side = np.zeros(r.shape) if approach is None else np.asarray(approach, float)
        T = np.tile(np.eye(4), (len(r), 1, 1))
        for i, joint in enumerate(self.joints):
            q = np.radians(joint.scale * r[:, i] + joint.zero_offset_deg
                           - side[:, i] * joint.backlash_deg / 2)
            a = np.asarray(joint.axis, float) / np.linalg.norm(joint.axis)
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            R = (np.eye(3) + np.sin(q)[:, None, None] * K
                 + (1.0 - np.cos(q))[:, None, None] * (K @ K))
            p = np.asarray(joint.point_mm, float)
            t = p - R @ p
            T[:, :3, 3] += np.einsum("sij,sj->si", T[:, :3, :3], t)
            T[:, :3, :3] = T[:, :3, :3] @ R
        return T

    def reading_jacobian_many(self, readings_deg: ArrayLike,
                              approach: ArrayLike | None = None) -> Array:
        """(S, 6, n) :meth:`reading_jacobian` at S stations' readings (S, n) at once."""
        r = np.asarray(readings_deg, float)
        side = np.zeros(r.shape) if approach is None else np.asarray(approach, float)
        T = np.tile(np.eye(4), (len(r), 1, 1))
        axes, points = [], []
        for i, joint in enumerate(self.joints):
            a = np.asarray(joint.axis, float) / np.linalg.norm(joint.axis)
            p = np.asarray(joint.point_mm, float)
            axes.append(T[:, :3, :3] @ a)
            points.append(T[:, :3, :3] @ p + T[:, :3, 3])
            q = np.radians(joint.scale * r[:, i] + joint.zero_offset_deg
                           - side[:, i] * joint.backlash_deg / 2)
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            R = (np.eye(3) + np.sin(q)[:, None, None] * K
                 + (1.0 - np.cos(q))[:, None, None] * (K @ K))
            T[:, :3, 3] += np.einsum("sij,sj->si", T[:, :3, :3], p - R @ p)
            T[:, :3, :3] = T[:, :3, :3] @ R
        J = np.zeros((len(r), 6, len(self.joints)))
        for i, joint in enumerate(self.joints):
            J[:, :3, i] = joint.scale * axes[i]
            J[:, 3:, i] = joint.scale * np.cross(axes[i], T[:, :3, 3] - points[i])
        return J

    def reading_jacobian(self, readings_deg: Sequence[float],
                         approach: Sequence[int] | None = None) -> Array:
        """(6, n) how ``T_base_end = [Exp(rho) R, t + kappa]`` moves per radian of each
        reading: column i is ``scale_i`` times joint i's twist at the current pose, its axis
        ``w`` turned by the joints before it and through the point ``p`` they carry it to,
        ``rho = w`` and ``kappa = w x (t - p)``."""
        q = self.angles_rad(readings_deg, approach)
        t = self.T_base_end(readings_deg, approach)[:3, 3]
        J = np.zeros((6, len(self.joints)))
        T = np.eye(4)
        for i, (joint, qi) in enumerate(zip(self.joints, q)):
            axis = np.asarray(joint.axis, float) / np.linalg.norm(joint.axis)
            point = np.asarray(joint.point_mm, float)
            w = T[:3, :3] @ axis
            p = T[:3, :3] @ point + T[:3, 3]
            J[:3, i] = joint.scale * w
            J[3:, i] = joint.scale * np.cross(w, t - p)
            R = matrix_from_rotvec(axis * qi)
            T = T @ homogeneous(R, point - R @ point)
        return J


IDEAL_HEAD = Chain((Joint("yaw", "yaw_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),
                    Joint("pitch", "pitch_deg", (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))))


def is_ideal(chain: Chain) -> bool:
    """Whether ``chain`` is :data:`IDEAL_HEAD` (tolerances aside: a datasheet's priors on the
    ideal head leave it the ideal head)."""
    return Chain(tuple(replace(j, tolerance=()) for j in chain.joints)) == IDEAL_HEAD


def head_chain(head: ArrayLike) -> Chain:
    """The :class:`Chain` of a pan/tilt head with parameters ``head``
    (:data:`HEAD_PARAMETERS`): yaw about ``e_y`` through the origin, then pitch about
    ``(cos skew, sin skew, 0)`` through ``(0, 0, d)``."""
    d, skew_deg, s_pitch, s_yaw, b_pitch, b_yaw = (float(v) for v in np.asarray(head, float))
    skew = np.radians(skew_deg)
    return Chain((Joint("yaw", "yaw_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), s_yaw, 0.0, b_yaw),
                  Joint("pitch", "pitch_deg", (float(np.cos(skew)), float(np.sin(skew)), 0.0),
                        (0.0, 0.0, d), s_pitch, 0.0, b_pitch)))


# Each joint's parameters, offsets from its nominal values: its axis turned by (u, v) about
# the two tangents of :func:`tangents`, its point moved by (u, v) along them, the reading's
# scale, zero and backlash (docs/formats.md, "Platform kinematics").
JOINT_PARAMETERS = ("axis_u_deg", "axis_v_deg", "point_u_mm", "point_v_mm", "scale",
                    "zero_offset_deg", "backlash_deg")
# Which tolerance of a joint (``platform.kinematics``' ``tolerance``) is each one's prior.
TOLERANCE_OF = {"axis_u_deg": "axis_deg", "axis_v_deg": "axis_deg", "point_u_mm": "point_mm",
                "point_v_mm": "point_mm", "scale": "scale", "zero_offset_deg": "zero_offset_deg",
                "backlash_deg": "backlash_deg"}
# The weak priors' 1 sigma where no tolerance is given: beyond any machined joint, narrow
# enough to hold a parameter the motions do not determine. Scale as a fraction.
DEFAULT_TOLERANCE = {"axis_deg": 3.0, "point_mm": 20.0, "scale": 0.02,
                     "zero_offset_deg": 5.0, "backlash_deg": 1.0}
TOLERANCES = tuple(DEFAULT_TOLERANCE)
# The pan/tilt head's six as chain parameters (the ideal head's tangents make them so: the
# pitch axis's turn about e_z is the skew, its point's shift along e_z the offset).
HEAD_NAMES = {"pitch.point_v_mm": "axis_offset_mm", "pitch.axis_v_deg": "axis_skew_deg",
              "pitch.scale": "pitch_scale", "yaw.scale": "yaw_scale",
              "pitch.backlash_deg": "pitch_backlash_deg", "yaw.backlash_deg": "yaw_backlash_deg"}
# Central-difference steps per parameter, in its unit; X's and the board's rad and mm.
_STEP = {"axis_u_deg": 1e-5, "axis_v_deg": 1e-5, "point_u_mm": 1e-5, "point_v_mm": 1e-5,
         "scale": 1e-8, "zero_offset_deg": 1e-5, "backlash_deg": 1e-5}
_STEP_ROTATION, _STEP_MM, _STEP_READING = 1e-7, 1e-5, 1e-7
# A parameter whose derivative lies within this share of the span of X's, the board's and
# the parameters kept before it is not determined at all: a gauge, or motions that do not
# reach it.
GAUGE_TOLERANCE = 1e-6
# Readings drawn to tell a gauge (no motion determines it) from a parameter these motions
# miss; seeded, so that a dataset's answer is the same every run.
GENERIC_STATIONS, GENERIC_SPAN_DEG, GENERIC_SEED = 40, 45.0, 20261224


def tangents(axis: ArrayLike) -> tuple[Array, Array]:
    """Two unit vectors square to ``axis`` and to each other, ``t2 = axis x t1``: ``t1`` the
    base axis after the axis's largest component, made square to it (for ``e_x``: ``e_y``,
    ``e_z``; for ``e_y``: ``e_z``, ``e_x``)."""
    t1, t2 = _tangents(tuple(float(v) for v in np.ravel(axis)))
    return t1.copy(), t2.copy()


@lru_cache(maxsize=256)
def _tangents(axis: tuple[float, ...]) -> tuple[Array, Array]:
    """:func:`tangents`, kept per axis: a fit asks for a joint's at every evaluation."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = int(np.argmax(np.abs(a)))
    t1 = np.eye(3)[(k + 1) % 3]
    t1 = t1 - (t1 @ a) * a
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(a, t1)


def parameter_names(chain: Chain) -> tuple[str, ...]:
    """Every parameter of ``chain``, ``joint.parameter``, joints in order."""
    return tuple(f"{j.name}.{p}" for j in chain.joints for p in JOINT_PARAMETERS)


def perturbed(chain: Chain, offsets: dict[str, float],
              bases: dict[str, tuple[ArrayLike, ArrayLike]] | None = None) -> Chain:
    """``chain`` with its parameters moved by ``offsets`` (names of :func:`parameter_names`,
    units of :data:`JOINT_PARAMETERS`), each axis and point along its joint's two tangents:
    :func:`tangents` of its axis, or ``bases[joint]`` where given (a fit's, whose nominal
    axis they were: tangents jump where an axis's two largest components tie)."""
    joints = []
    for j in chain.joints:
        def d(p: str, name: str = j.name) -> float:
            return float(offsets.get(f"{name}.{p}", 0.0))

        a0 = np.asarray(j.axis, float) / np.linalg.norm(j.axis)
        if bases is not None and j.name in bases:
            # The given tangents, made square to this axis (a fitted one is a little off).
            u = np.asarray(bases[j.name][0], float)
            t1 = u - (u @ a0) * a0
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(a0, t1)
        else:
            t1, t2 = tangents(a0)
        axis = matrix_from_rotvec(np.radians(d("axis_u_deg")) * t1 +
                                  np.radians(d("axis_v_deg")) * t2) @ a0
        point = np.asarray(j.point_mm, float) + d("point_u_mm") * t1 + d("point_v_mm") * t2
        joints.append(replace(j, axis=(float(axis[0]), float(axis[1]), float(axis[2])),
                              point_mm=(float(point[0]), float(point[1]), float(point[2])),
                              scale=j.scale + d("scale"),
                              zero_offset_deg=j.zero_offset_deg + d("zero_offset_deg"),
                              backlash_deg=j.backlash_deg + d("backlash_deg")))
    return Chain(tuple(joints))


def prior_sigma(chain: Chain, name: str) -> float:
    """The prior 1 sigma of parameter ``name``: its joint's tolerance, else the default."""
    joint, p = name.split(".", 1)
    tolerance = dict(next(j for j in chain.joints if j.name == joint).tolerance)
    kind = TOLERANCE_OF[p]
    return float(tolerance.get(kind, DEFAULT_TOLERANCE[kind]))


def label(chain: Chain, name: str) -> str:
    """How a parameter is called in files and reports: the pan/tilt head's six by their
    names (:data:`HEAD_PARAMETERS`) on the ideal head, else ``joint.parameter``."""
    return HEAD_NAMES.get(name, name) if is_ideal(chain) else name


@dataclass(frozen=True)
class ChainFit:
    """X, the board pose and a chain's parameters, fitted together.

    Attributes
    ----------
    X : (4, 4) ``T_end_cam``.
    T_base_board : (4, 4).
    fitted, nominal : the chain fitted, and the nominal one it started from.
    free : the parameters solved for (their labels, :func:`label`), with ``offsets`` from
        nominal and ``sigma`` (their units, :data:`JOINT_PARAMETERS`).
    estimated, held : the labels the data determined, and those held with why (a gauge, not
        reached by these motions, held by its prior, not asked for).
    covariance : (6, 6) of X (rotation vector rad, left perturbation, then translation mm),
        marginal over the board, the chain and the readings.
    corner_sigma_px : the corner noise the residuals estimate (nan for board poses).
    rss : whitened residual sum of squares at the solution, and ``n_rows`` its rows.
    joint_covariance : (6 + k, 6 + k): X (as ``covariance``) then the ``free`` parameters.
    whitening_px : the corner noise the residuals were whitened by (rss's).
    """

    X: Array
    T_base_board: Array
    fitted: Chain
    nominal: Chain
    free: tuple[str, ...]
    offsets: Array
    sigma: Array
    estimated: tuple[str, ...]
    held: tuple[tuple[str, str], ...]
    covariance: Array
    corner_sigma_px: float
    rss: float
    n_rows: int
    joint_covariance: Array
    whitening_px: Any  # float px; for board poses a (6,) as pose_sigma
    # Board poses only: each component's noise the residuals estimate (rotation rad about
    # the camera's axes, then translation mm); corner_sigma_px is then nan.
    pose_sigma: Array | None = None
    # Per station, its observation rows' whitened residual sum of squares at the solution,
    # and those rows' count: chi-square on about rows less its readings where the model
    # explains it.
    station_rss: Array | None = None
    station_rows: Array | None = None

    def chain(self) -> Chain:
        """The fitted chain."""
        return self.fitted

    @property
    def names(self) -> tuple[str, ...]:
        """The ``free`` parameters' chain names (:func:`parameter_names`)."""
        chain_name = {v: k for k, v in HEAD_NAMES.items()} if is_ideal(self.nominal) \
            else {}
        return tuple(chain_name.get(n, n) for n in self.free)

    @property
    def head(self) -> Array:
        """The pan/tilt head's six (:data:`HEAD_PARAMETERS`) of a fit of the ideal head."""
        return NOMINAL_HEAD + self._head_vector(self.offsets)

    @property
    def head_sigma(self) -> Array:
        """Their 1 sigma, 0 where not solved for."""
        return self._head_vector(self.sigma)

    def _head_vector(self, values: Array) -> Array:
        if not is_ideal(self.nominal):
            raise InputError("the head's six parameters are the ideal pan/tilt head's; this "
                             "chain is another")
        out = np.zeros(len(HEAD_PARAMETERS))
        for name, v in zip(self.free, values):
            if name in HEAD_PARAMETERS:
                out[HEAD_PARAMETERS.index(name)] = v
        return out


HeadFit = ChainFit  # a fit of the pan/tilt head is a chain's


def _readings_of(stations: Sequence[CornerStation]) -> Array:
    """(S, 2) the pan/tilt stations' readings in the ideal head's joint order (yaw, pitch),
    deg."""
    if any(s.encoder_rad is None for s in stations):
        raise InputError("the head's kinematics need pan/tilt stations (pitch and yaw "
                         "readings)")
    return np.degrees(np.array([[s.encoder_rad[1], s.encoder_rad[0]] for s in stations],
                               float))


def _station_poses(chain: Chain, readings_deg: Array, approach: Array | None,
                   X: Array, B: Array) -> Array:
    """(S, 6) each station's ``T_cam_board`` as rotation vector (rad, times 1000 mm, so that
    a turn weighs as the shift it makes a metre away) and translation (mm)."""
    T = np.linalg.solve(chain.T_base_end_many(readings_deg, approach) @ X,
                        np.broadcast_to(B, (len(readings_deg), 4, 4)))
    return np.concatenate([1000.0 * rotvec_from_matrix(T[:, :3, :3]), T[:, :3, 3]], axis=1)


def _pose_columns(chain: Chain, names: Sequence[str], readings_deg: Array,
                  approach: Array | None, X: Array, B: Array) -> Array:
    """(6 S, 12 + len(names)) the stations' poses' derivatives by X's and the board's left
    perturbations and by each parameter, central differences."""
    def poses(z: Array, offsets: dict[str, float]) -> Array:
        Xz = homogeneous(matrix_from_rotvec(z[0:3]) @ X[:3, :3], X[:3, 3] + z[3:6])
        Bz = homogeneous(matrix_from_rotvec(z[6:9]) @ B[:3, :3], B[:3, 3] + z[9:12])
        return _station_poses(perturbed(chain, offsets), readings_deg, approach, Xz,
                              Bz).ravel()

    cols = []
    for i in range(12):
        h = _STEP_ROTATION if i % 6 < 3 else _STEP_MM
        e = np.zeros(12)
        e[i] = h
        cols.append((poses(e, {}) - poses(-e, {})) / (2 * h))
    for name in names:
        h = _STEP[name.split(".", 1)[1]]
        cols.append((poses(np.zeros(12), {name: h}) - poses(np.zeros(12), {name: -h}))
                    / (2 * h))
    return np.stack(cols, axis=1)


def _preference(chain: Chain) -> list[str]:
    """The order in which parameters are taken into the fit, each kept where the ones before
    it and X and the board pose do not already account for it: the readings' scales and
    backlash first, then the axes and points from the last joint to the first (so the first
    joint's axis is the one held: the base frame's, absorbed by the board pose), the zeros
    last (X and the board pose absorb the outer ones)."""
    joints = [j.name for j in chain.joints]
    order = [f"{j}.{p}" for p in ("scale", "backlash_deg") for j in joints]
    order += [f"{j}.{p}" for j in reversed(joints)
              for p in ("axis_v_deg", "axis_u_deg", "point_v_mm", "point_u_mm")]
    return order + [f"{j}.zero_offset_deg" for j in reversed(joints)]


def _independent(columns: Array, start: int, tolerance: float) -> list[bool]:
    """For each column from ``start`` on, whether it adds a direction to the span of the
    columns before it that were kept (Gram-Schmidt, twice, on unit columns)."""
    basis: list[Array] = []
    kept = []
    for i in range(columns.shape[1]):
        c = columns[:, i] / max(float(np.linalg.norm(columns[:, i])), 1e-300)
        for _ in range(2):
            for b in basis:
                c = c - (b @ c) * b
        new = bool(np.linalg.norm(c) > tolerance)
        if new:
            basis.append(c / np.linalg.norm(c))
        if i >= start:
            kept.append(new)
        elif not new:
            raise GeometryError("these motions leave X and the board pose undetermined "
                                "(about one axis only?): no kinematic fit can help")
    return kept


def identify(chain: Chain, readings_deg: ArrayLike, approach: ArrayLike | None, X: Array,
             B: Array, candidates: Sequence[str] | None = None
             ) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """Which of ``chain``'s parameters (``candidates``, :func:`parameter_names`; default all)
    the stations at ``readings_deg`` (S, n joints) can determine with X and the board pose,
    and which are held, and why.

    A parameter is a gauge where, at any readings (a seeded spread of them), its derivative
    of the stations' board poses lies in the span of X's, the board pose's and those kept
    before it (:func:`_preference`'s order): X and the board pose absorb it, and a convention
    holds it. Of the others, one these stations' poses do not move independently is not
    reached by these motions. Backlash needs ``approach`` (S, n signs), and both signs at its
    joint.
    """
    readings = np.asarray(readings_deg, float)
    sides = None if approach is None else np.asarray(approach, int)
    wanted = set(parameter_names(chain) if candidates is None else candidates)
    unknown = wanted - set(parameter_names(chain))
    if unknown:
        raise InputError(f"unknown chain parameters: {', '.join(sorted(unknown))}")
    held: list[tuple[str, str]] = []
    names = []
    for name in _preference(chain):
        if name not in wanted:
            continue
        joint = [j.name for j in chain.joints].index(name.split(".", 1)[0])
        if name.endswith("backlash_deg"):
            if sides is None:
                held.append((name, "not estimated (no approach recorded)"))
                continue
            if len(set(sides[:, joint])) < 2:
                held.append((name, "not estimated (every station reached this joint from "
                                   "one side)"))
                continue
        names.append(name)
    rng = np.random.default_rng(GENERIC_SEED)
    centre = readings.mean(axis=0)
    generic = centre + rng.uniform(-GENERIC_SPAN_DEG, GENERIC_SPAN_DEG,
                                   (GENERIC_STATIONS, readings.shape[1]))
    generic_sides = rng.choice([-1, 1], generic.shape)
    gauge = _independent(_pose_columns(chain, names, generic, generic_sides, X, B), 12,
                         GAUGE_TOLERANCE)
    names_left = [n for n, ok in zip(names, gauge) if ok]
    held += [(n, "a gauge: X and the board pose absorb it, and it is held at its nominal "
                 "value") for n, ok in zip(names, gauge) if not ok]
    reached = _independent(_pose_columns(chain, names_left, readings, sides, X, B), 12,
                           GAUGE_TOLERANCE)
    held += [(n, "these motions do not determine it") for n, ok in zip(names_left, reached)
             if not ok]
    return tuple(n for n, ok in zip(names_left, reached) if ok), tuple(held)


@dataclass(frozen=True)
class PoseStation:
    """A station seen as a board pose alone (a dataset of board poses, no corners): the chain
    fit's residual is then the pose's, rotation (rad, camera frame) and translation (mm)."""

    group: int
    station: int
    T_cam_board: Array


@dataclass(frozen=True)
class _ChainProblem:
    """The chain fit's least-squares problem: ``z`` = X's and the board's left perturbations
    (rotation vector rad, translation mm), the free parameters' offsets from nominal, and
    each station's reading errors (rad, joint order); whitened residuals of the corners, then
    the priors."""

    free: tuple[str, ...]
    n: int
    n_joints: int
    n_corner_rows: int  # the observations' rows: corners' (2 each), or poses' (6 each)
    n_params: int
    n_rows: int
    residuals: Callable[[Array, Any], Array]
    unpack: Callable[[Array], tuple[Array, Array, Chain, Array]]
    sparsity: Any  # scipy.sparse.lil_matrix, (rows, params) of 0/1
    poses: bool = False  # PoseStation observations; the noise is then a (6,) per component
    counts: tuple[int, ...] = ()  # per station, its rows / 2 (corners, or 3 for a pose)
    # The residuals' Jacobian, dense (n_rows, n_params), analytic (corners only; None for
    # poses, whose Jacobian is by finite differences over ``sparsity``).
    jacobian: Callable[[Array, Any], Array] | None = None

    @classmethod
    def build(cls, stations: Sequence[CornerStation] | Sequence[PoseStation],
              readings_deg: ArrayLike, camera: CameraModel | None, nominal: Chain, X0: Array,
              B0: Array, reading_sigma_rad: float, approach: ArrayLike | None,
              free: Sequence[str]) -> _ChainProblem:
        """The problem about the start ``X0``, ``B0`` and the ``nominal`` chain."""
        from scipy.sparse import lil_matrix

        readings = np.asarray(readings_deg, float)
        n, m = readings.shape
        if n != len(stations) or m != len(nominal.joints):
            raise InputError(f"readings for {n} stations of {m} joints, for {len(stations)} "
                             f"stations of a chain of {len(nominal.joints)}")
        poses = all(isinstance(s, PoseStation) for s in stations)
        if not poses and (camera is None or
                          not all(isinstance(s, CornerStation) for s in stations)):
            raise InputError("the chain's fit takes corners with a camera, or board poses")
        sides = None if approach is None else np.asarray(approach, int)
        k = len(free)
        prior = np.array([prior_sigma(nominal, name) for name in free])
        counts = [3 if poses else len(s.q_px) for s in stations]  # type: ignore[union-attr]
        n_corner_rows = 2 * sum(counts)

        def unpack(z: Array) -> tuple[Array, Array, Chain, Array]:
            X = homogeneous(matrix_from_rotvec(z[0:3]) @ X0[:3, :3], X0[:3, 3] + z[3:6])
            B = homogeneous(matrix_from_rotvec(z[6:9]) @ B0[:3, :3], B0[:3, 3] + z[9:12])
            chain = perturbed(nominal, dict(zip(free, z[12:12 + k])))
            return X, B, chain, z[12 + k:].reshape(n, m)

        if poses:
            seen = np.stack([s.T_cam_board for s in stations])
        else:
            p_board = np.concatenate([s.p_board_mm for s in stations])  # type: ignore[union-attr]
            q_obs = np.concatenate([s.q_px for s in stations])  # type: ignore[union-attr]
            sid = np.repeat(np.arange(n), counts)

        def residuals(z: Array, noise: Any) -> Array:
            X, B, chain, delta = unpack(z)
            # Each station's T_cam_board, then every corner through one projection, or the
            # pose's own error (camera frame).
            T = np.linalg.solve(chain.T_base_end_many(readings + np.degrees(delta), sides)
                                @ X, np.broadcast_to(B, (n, 4, 4)))
            if poses:
                turn = rotvec_from_matrix(T[:, :3, :3] @ seen[:, :3, :3].transpose(0, 2, 1))
                r_obs = (np.concatenate([turn, T[:, :3, 3] - seen[:, :3, 3]], axis=1)
                         / noise).ravel()
            else:
                assert camera is not None
                p_cam = np.einsum("kij,kj->ki", T[sid, :3, :3], p_board) + T[sid, :3, 3]
                r_obs = ((project(p_cam, camera) - q_obs) / noise).ravel()
            return np.concatenate([r_obs, z[12:12 + k] / prior,
                                   delta.ravel() / reading_sigma_rad])

        n_params = 12 + k + m * n
        n_rows = n_corner_rows + k + m * n
        sparsity = lil_matrix((n_rows, n_params), dtype=int)
        row = 0
        for i, c in enumerate(counts):
            rows = 2 * c
            sparsity[row:row + rows, :12 + k] = 1
            sparsity[row:row + rows, 12 + k + m * i:12 + k + m * (i + 1)] = 1
            row += rows
        for j in range(k + m * n):
            sparsity[row + j, 12 + j] = 1
        jacobian = None
        if not poses:
            assert camera is not None
            jacobian = _corner_jacobian(readings, sides, camera, nominal, tuple(free),
                                        prior, reading_sigma_rad, p_board, sid, unpack,
                                        n_corner_rows + k + m * n, 12 + k + m * n)
        return cls(tuple(free), n, m, n_corner_rows, n_params, n_rows, residuals, unpack,
                   sparsity, poses, tuple(counts), jacobian)

    def noise_of(self, z: Array, noise: Any, jac: Any = None) -> Any:
        """The observations' noise the residuals at ``z`` (whitened by ``noise``) estimate:
        the corners' px over their rows less X's and the board pose's 12 unknowns; or each
        pose component's sigma (rotation rad about the camera's axes, then mm) over its rows
        less their leverages in the whitened Jacobian ``jac`` at ``z``, when given. A
        station's reading errors absorb two of its six pose rows, which a count of unknowns
        would miss; of its 2 x 42 corner rows, they absorb the same two, which it may."""
        r = self.residuals(z, noise)[:self.n_corner_rows]
        dof = max(self.n_corner_rows - 12, 1)
        if not self.poses:
            return max(float(np.sqrt(np.sum((r * noise) ** 2) / dof)), 1e-6)
        e2 = (r.reshape(-1, 6) * noise) ** 2
        if jac is None:
            free = np.full(6, dof / 6)
        else:
            J = jac.toarray() if hasattr(jac, "toarray") else np.asarray(jac)
            Q, _ = np.linalg.qr(J)
            leverage = np.sum(Q[:self.n_corner_rows] ** 2, axis=1).reshape(-1, 6)
            free = np.maximum(np.sum(1.0 - leverage, axis=0), 1.0)
        return np.maximum(np.sqrt(e2.sum(axis=0) / free), 1e-9)


def _corner_jacobian(readings: Array, sides: Array | None, camera: CameraModel,
                     nominal: Chain, free: tuple[str, ...], prior: Array,
                     reading_sigma_rad: float, p_board: Array, sid: NDArray[np.intp],
                     unpack: Callable[[Array], tuple[Array, Array, Chain, Array]],
                     n_rows: int, n_params: int) -> Callable[[Array, Any], Array]:
    """The corner problem's Jacobian, analytic but for the chain parameters' twists (central
    differences of the chain's poses alone, not of the residuals). With ``p_cam = R_X^T
    (R_be^T (R_B p + t_B - t_be) - t_X)``, ``G = dq/dp_cam R_X^T`` and ``H = G R_be^T``:
    ``dq/dphi_X = G [v]x J_l``, ``dq/dt_X = -G``, ``dq/dphi_B = -H [R_B p]x J_l``,
    ``dq/dt_B = H``, and a twist ``[rho; kappa]`` of ``T_base_end`` moves ``q`` by
    ``[H [w - t_be]x, -H]``: a reading by its joint's twist (:meth:`Chain.reading_jacobian`),
    a parameter by the twist its change makes."""
    from mmv.calibration.camera import project_with_jacobian
    from mmv.calibration.geometry import cross
    from mmv.calibration.map_problem import shared_pose_columns

    n, m = readings.shape
    k = len(free)
    P = len(sid)
    steps = np.array([_STEP[name.split(".", 1)[1]] for name in free])
    reading_cols = 12 + k + m * sid[:, None] + np.arange(m)[None, :]  # (P, m)

    def jacobian(z: Array, sigma_px: Any) -> Array:
        X, B, chain, delta = unpack(z)
        moved = readings + np.degrees(delta)
        T_be = chain.T_base_end_many(moved, sides)
        R_X, t_X, R_B, t_B = X[:3, :3], X[:3, 3], B[:3, :3], B[:3, 3]
        R_be, t_be = T_be[sid, :3, :3], T_be[sid, :3, 3]
        Rp = p_board @ R_B.T
        d = Rp + t_B - t_be
        p_end = np.einsum("pji,pj->pi", R_be, d)
        v = p_end - t_X
        _, D = project_with_jacobian(v @ R_X, camera)
        Jc = np.zeros((P, 2, n_params))
        _, H = shared_pose_columns(Jc, D, R_X, R_be, v, Rp, z)
        twist = np.concatenate([cross(H, d[:, None, :]), -H], axis=2)  # (P, 2, 6)
        if k:
            offsets = dict(zip(free, z[12:12 + k]))
            Gp = np.zeros((n, 6, k))
            for j, (name, h) in enumerate(zip(free, steps)):
                up = perturbed(nominal, {**offsets, name: offsets[name] + h})
                down = perturbed(nominal, {**offsets, name: offsets[name] - h})
                T1, T0 = up.T_base_end_many(moved, sides), down.T_base_end_many(moved, sides)
                Gp[:, :3, j] = rotvec_from_matrix(T1[:, :3, :3] @
                                                  T0[:, :3, :3].transpose(0, 2, 1)) / (2 * h)
                Gp[:, 3:, j] = (T1[:, :3, 3] - T0[:, :3, 3]) / (2 * h)
            Jc[:, :, 12:12 + k] = np.einsum("pat,ptj->paj", twist, Gp[sid])
        Jr = np.einsum("pat,ptj->paj", twist,
                       chain.reading_jacobian_many(moved, sides)[sid])  # (P, 2, m)
        rows = np.arange(P)
        for i in range(m):
            for a in range(2):
                Jc[rows, a, reading_cols[:, i]] = Jr[:, a, i]
        J = np.zeros((n_rows, n_params))
        J[:2 * P] = Jc.reshape(2 * P, n_params) / sigma_px
        J[2 * P + np.arange(k), 12 + np.arange(k)] = 1.0 / prior
        J[2 * P + k + np.arange(m * n), 12 + k + np.arange(m * n)] = 1.0 / reading_sigma_rad
        return J

    return jacobian


def fit_chain(stations: Sequence[CornerStation] | Sequence[PoseStation],
              readings_deg: ArrayLike, camera: CameraModel | None, nominal: Chain, X0: Array,
              B0: Array, reading_sigma_rad: float, corner_sigma_px: Any,
              approach: ArrayLike | None = None, estimate: Sequence[str] | None = None,
              noise_from_residuals: bool = True) -> ChainFit:
    """Fit X, the board pose, the chain's parameters and every reading's error to the corners
    of ``stations`` (or their board poses, :class:`PoseStation`).

    Parameters
    ----------
    stations : the stations' corners, or board poses (their own readings are
        ``readings_deg``).
    readings_deg : (S, n) each station's readings, deg, in the chain's joint order.
    camera : the intrinsics.
    nominal : the chain the readings go through before the fit (its tolerances the priors).
    X0, B0 : (4, 4) the start: X and ``T_base_board`` (of the nominal chain).
    reading_sigma_rad : each reading's prior 1 sigma (the encoder's quantisation).
    corner_sigma_px : the corner noise the residuals are whitened by at the start; for board
        poses a (6,) per component (rotation rad about the camera's axes, then mm), or None:
        the start's residuals'.
    approach : (S, n) signs, from which side each joint reached its reading; None: not
        recorded (no backlash estimated).
    estimate : the parameters to estimate where identifiable (:func:`parameter_names`);
        None: every one (:func:`identify` holds the gauges); () none, the nominal chain's
        own refinement.
    noise_from_residuals : whiten by the corner noise the residuals estimate (solving again
        where it differs from ``corner_sigma_px`` by more than NOISE_TOLERANCE); False keeps
        ``corner_sigma_px``, as for two fits whose residual sums are compared.
    """
    if estimate is not None and not estimate:
        free: tuple[str, ...] = ()
        held: tuple[tuple[str, str], ...] = ()
    else:
        free, held = identify(nominal, readings_deg, approach, X0, B0, estimate)
    # Backlash is a gap, never below zero: one fitted below it (no backlash seen, within its
    # noise or not) is held at its nominal value, and the rest solved again without it,
    # until none is. Each round holds the one furthest below (in its sigmas): another may
    # be below only through its correlation with that one. It ends, as each round holds one.
    while True:
        fit = _solve_chain(stations, readings_deg, camera, nominal, X0, B0,
                           reading_sigma_rad, corner_sigma_px, approach, free, held,
                           noise_from_residuals)
        below = [(chain_name, v, sd) for chain_name, v, sd in zip(fit.names, fit.offsets,
                                                                  fit.sigma)
                 if chain_name.endswith("backlash_deg")
                 and _nominal_value(nominal, chain_name) + v < 0]
        if not below:
            return fit
        chain_name, v, sd = min(below, key=lambda b: (_nominal_value(nominal, b[0]) + b[1])
                                / max(b[2], 1e-12))
        held = held + ((chain_name, f"fitted below zero "
                                    f"({_nominal_value(nominal, chain_name) + v:+.4f} +- "
                                    f"{sd:.4f} deg), which no gear has: held at its nominal "
                                    "value"),)
        free = tuple(n for n in free if n != chain_name)


def _nominal_value(chain: Chain, name: str) -> float:
    """The nominal value of a scale, zero or backlash parameter (0 for an axis or point's
    offset, which has none of its own)."""
    joint, p = name.split(".", 1)
    j = next(j for j in chain.joints if j.name == joint)
    return float({"scale": j.scale, "zero_offset_deg": j.zero_offset_deg,
                  "backlash_deg": j.backlash_deg}.get(p, 0.0))


def _solve_chain(stations: Sequence[CornerStation] | Sequence[PoseStation],
                 readings_deg: ArrayLike, camera: CameraModel | None, nominal: Chain,
                 X0: Array, B0: Array, reading_sigma_rad: float, corner_sigma_px: Any,
                 approach: ArrayLike | None, free: tuple[str, ...],
                 held: tuple[tuple[str, str], ...], noise_from_residuals: bool) -> ChainFit:
    """:func:`fit_chain` with the parameters ``free`` (chain names) solved for, and ``held``
    (chain names, with why) said."""
    from scipy.optimize import least_squares

    pb = _ChainProblem.build(stations, readings_deg, camera, nominal, X0, B0,
                             reading_sigma_rad, approach, free)
    k = len(free)
    # Whitened by the corner noise given; where the residuals estimate another (a start that
    # absorbed the chain's misfit into its noise), solved again whitened by theirs, from
    # where the last solve ended.
    z0 = np.zeros(pb.n_params)
    if pb.poses:
        sigma: Any = pb.noise_of(z0, np.ones(6)) if corner_sigma_px is None else \
            np.asarray(corner_sigma_px, float)
    else:
        sigma = float(corner_sigma_px)
    for _ in range(NOISE_PASSES):
        used = sigma  # what this solve, its rss and its covariance are whitened by
        how: dict[str, Any] = {"jac_sparsity": pb.sparsity} if pb.jacobian is None else \
            {"jac": pb.jacobian}
        sol = least_squares(pb.residuals, z0, args=(sigma,), method="trf", x_scale="jac",
                            xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=400, **how)
        if not np.all(np.isfinite(sol.x)):
            raise GeometryError("the chain's fit did not converge")
        sigma_est = pb.noise_of(sol.x, used, sol.jac)
        if not noise_from_residuals or _noise_agrees(sigma_est, sigma):
            break
        sigma, z0 = sigma_est, sol.x
    X, B, chain, _ = pb.unpack(sol.x)
    J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    cov = np.linalg.pinv(J.T @ J)
    cov = (cov + cov.T) / 2  # pinv's rounding leaves it a few ulps off symmetric
    sd = np.sqrt(np.clip(np.diag(cov)[12:12 + k], 0, None))
    estimated, prior_held = [], []
    for name, s in zip(free, sd):
        if s > HELD_SHARE * prior_sigma(nominal, name):
            prior_held.append((label(nominal, name),
                               "the motions do not determine it: its prior holds it"))
        else:
            estimated.append(label(nominal, name))
    held_out = [(label(nominal, n), why) for n, why in held] + prior_held
    keep = np.r_[0:6, 12:12 + k]
    rows = np.array(pb.counts) * 2
    per_station = np.add.reduceat(sol.fun[:pb.n_corner_rows] ** 2,
                                  np.r_[0, np.cumsum(rows)[:-1]])
    return ChainFit(X, B, chain, nominal, tuple(label(nominal, n) for n in free),
                    sol.x[12:12 + k].copy(), sd, tuple(estimated), tuple(held_out),
                    cov[:6, :6], float("nan") if pb.poses else sigma_est,
                    float(np.sum(sol.fun**2)), pb.n_rows, cov[np.ix_(keep, keep)], used,
                    np.asarray(sigma_est) if pb.poses else None, per_station, rows)


def _noise_agrees(estimate: Any, used: Any) -> bool:
    """Whether the noise the residuals estimate is within NOISE_TOLERANCE of the one they
    were whitened by: the corners' px, or each pose component's."""
    return bool(np.max(np.abs(np.asarray(estimate) / np.asarray(used) - 1)) < NOISE_TOLERANCE)


def _head_estimate(estimate: Sequence[str]) -> list[str]:
    """The chain parameters of the head's ``estimate`` (:data:`HEAD_PARAMETERS`)."""
    unknown = set(estimate) - set(HEAD_PARAMETERS)
    if unknown:
        raise InputError(f"unknown head parameters: {', '.join(sorted(unknown))}")
    chain_name = {v: k for k, v in HEAD_NAMES.items()}
    return [chain_name[p] for p in estimate]


def fit_head(stations: Sequence[CornerStation], camera: CameraModel, X0: Array, B0: Array,
             reading_sigma_rad: float, corner_sigma_px: float,
             approach: Sequence[Sequence[int]] | None = None,
             estimate: Sequence[str] = HEAD_PARAMETERS,
             noise_from_residuals: bool = True) -> ChainFit:
    """:func:`fit_chain` of the pan/tilt head: the ideal head's chain, ``estimate`` of
    :data:`HEAD_PARAMETERS` (the six the head's motions can determine; its gauges held),
    ``approach`` per station (yaw sign, pitch sign)."""
    names = _head_estimate(estimate)
    fit = fit_chain(stations, _readings_of(stations), camera, IDEAL_HEAD, X0, B0,
                    reading_sigma_rad, corner_sigma_px, approach, names,
                    noise_from_residuals)
    asked = set(estimate)
    return replace(fit, held=fit.held + tuple((p, "not asked for") for p in HEAD_PARAMETERS
                                              if p not in asked))


# The head's parameters earn their place when the ideal head's fit is this unlikely against
# them (the likelihood-ratio test of the nested models on the whitened residuals).
HEAD_CHOICE_P = 1e-3


@dataclass(frozen=True)
class HeadChoice:
    """The nominal chain (the ideal head, for a pan/tilt unit) against the fitted one, on the
    same stations and the same residuals.

    ``statistic`` is the drop in the whitened residual sum of squares the chain's parameters
    bring, chi-square on ``dof`` (the parameters estimated) under the nominal chain; ``p`` its
    tail. ``chosen`` is the fit the data ask for: the fitted chain's when ``p <
    HEAD_CHOICE_P``.
    """

    ideal: ChainFit
    head: ChainFit
    statistic: float
    dof: int
    p: float
    # (group, station) of the stations the fit dropped as unexplained (a dataset's own
    # chain, which refine did not judge first).
    rejected: tuple[tuple[int, int], ...] = ()

    @property
    def head_chosen(self) -> bool:
        """Whether the chain's parameters earned their place."""
        return self.dof > 0 and self.p < HEAD_CHOICE_P

    @property
    def chosen(self) -> ChainFit:
        """The fit the data ask for."""
        return self.head if self.head_chosen else self.ideal

    @property
    def nominal_is_ideal(self) -> bool:
        """Whether the nominal chain is the ideal pan/tilt head (whose fit refine is)."""
        return is_ideal(self.ideal.nominal)


# A fitted parameter within this many of its sigmas of its nominal value is, with prune,
# held there and the rest fitted again: its estimate would add more variance to X than the
# bias it removes (each parameter's Wald test).
PRUNE_Z = 2.0


def choose_chain(stations: Sequence[CornerStation], readings_deg: ArrayLike,
                 camera: CameraModel, nominal: Chain, X0: Array, B0: Array,
                 reading_sigma_rad: float, corner_sigma_px: float,
                 approach: ArrayLike | None = None, prune: bool = False) -> HeadChoice:
    """Fit the nominal chain and the chain with every parameter the motions determine
    (:func:`fit_chain`), and test the one against the other. Both are whitened by the fitted
    chain's corner noise, so that their residual sums compare: the nominal chain's misfit
    shows as its excess, not as its noise. With ``prune``, the parameters the fit finds
    within PRUNE_Z sigmas of nominal are held, and the others fitted again first."""
    from mmv.calibration.chi2 import chi2_sf

    head = fit_chain(stations, readings_deg, camera, nominal, X0, B0, reading_sigma_rad,
                     corner_sigma_px, approach)
    if prune:
        z = {n: float(v / s) for n, label_, v, s in zip(head.names, head.free, head.offsets,
                                                        head.sigma)
             if label_ in head.estimated and s > 0}
        weak = [n for n, v in z.items() if abs(v) < PRUNE_Z]
        strong = [n for n in z if n not in weak]
        if weak and strong:
            reduced = fit_chain(stations, readings_deg, camera, nominal, X0, B0,
                                reading_sigma_rad, head.whitening_px, approach, strong)
            said = tuple((label(nominal, n), f"within {PRUNE_Z:g} sigma of nominal "
                                             f"({z[n]:+.1f}): held there")
                         for n in weak)
            head = replace(reduced, held=reduced.held + said)
    ideal = fit_chain(stations, readings_deg, camera, nominal, X0, B0, reading_sigma_rad,
                      head.whitening_px, approach, estimate=(), noise_from_residuals=False)
    # Both sums whitened by the one corner noise: the fitted chain's.
    dof = len(head.estimated) + sum(1 for _, why in head.held if "prior holds" in why)
    statistic = max(ideal.rss - head.rss, 0.0)
    p = float(chi2_sf(dof, statistic)) if dof > 0 else 1.0
    return HeadChoice(ideal, head, float(statistic), dof, p)


def choose_head(stations: Sequence[CornerStation], camera: CameraModel, X0: Array, B0: Array,
                reading_sigma_rad: float, corner_sigma_px: float,
                approach: Sequence[Sequence[int]] | None = None) -> HeadChoice:
    """:func:`choose_chain` of the pan/tilt head (the ideal head's chain; ``approach`` per
    station, yaw sign then pitch sign)."""
    return choose_chain(stations, _readings_of(stations), camera, IDEAL_HEAD, X0, B0,
                        reading_sigma_rad, corner_sigma_px, approach)


@dataclass(frozen=True)
class HeadPrediction:
    """Views no fit used, predicted by the ideal head's fit and by the head's: the corner
    RMS, px, over ``views`` views, and ``floor_px``, what a perfect calibration would leave:
    the corners' noise and the views' own readings' (docs/method.md, "The head's own
    parameters")."""

    views: int
    ideal_rms_px: float
    head_rms_px: float
    floor_px: float


def prediction_rms_px(chain: Chain, X: Array, T_base_board: Array, camera: CameraModel,
                      readings_deg: Sequence[Sequence[float]],
                      approach: Sequence[Sequence[int] | None],
                      q_px: Sequence[Array], p_board_mm: Array) -> float:
    """RMS, px, of the detected corners ``q_px`` of views at ``readings_deg`` (chain order)
    from where ``chain``, X and the board pose put the board's corners ``p_board_mm``.

    Each detected corner is taken against the nearest predicted one: the corner order of a
    symmetric board's view is then no question, and a prediction off by less than half a
    square, as any calibration that explains its views is, matches every corner rightly.
    """
    from scipy.spatial import cKDTree

    sq, n = 0.0, 0
    for r, a, q in zip(readings_deg, approach, q_px):
        d, _ = cKDTree(_predicted(chain, X, T_base_board, camera, r, a, p_board_mm)).query(
            np.asarray(q, float))
        sq += float(np.sum(d**2))
        n += len(d)
    if n == 0:
        raise InputError("no corners to predict")
    return float(np.sqrt(sq / n))


def prediction_floor_px(chain: Chain, X: Array, T_base_board: Array, camera: CameraModel,
                        readings_deg: Sequence[Sequence[float]],
                        approach: Sequence[Sequence[int] | None], n_corners: Sequence[int],
                        p_board_mm: Array, corner_sigma_px: float,
                        reading_sigma_deg: float) -> float:
    """The RMS, px, that :func:`prediction_rms_px` would give with the true calibration: each
    corner's own noise (``corner_sigma_px`` per coordinate) and each view's readings' (the
    pixels' derivative by each reading, by central differences, times
    ``reading_sigma_deg``), over the views' ``n_corners`` corners."""
    sq, n = 0.0, 0
    h = 1e-3  # deg: the pixels are smooth in the readings far beyond this
    for r, a, m in zip(readings_deg, approach, n_corners):
        moved = 0.0
        for i in range(len(r)):
            up, down = list(r), list(r)
            up[i] += h
            down[i] -= h
            dq = (_predicted(chain, X, T_base_board, camera, up, a, p_board_mm) -
                  _predicted(chain, X, T_base_board, camera, down, a, p_board_mm)) / (2 * h)
            moved += float(np.mean(np.sum(dq**2, axis=1)))
        sq += m * (2 * corner_sigma_px**2 + reading_sigma_deg**2 * moved)
        n += m
    return float(np.sqrt(sq / n)) if n else 0.0


def _predicted(chain: Chain, X: Array, T_base_board: Array, camera: CameraModel,
               readings_deg: Sequence[float], approach: Sequence[int] | None,
               p_board_mm: Array) -> Array:
    """(N, 2) px where the board's corners appear at ``readings_deg``."""
    T_cam_board = invert(chain.T_base_end(readings_deg, approach) @ X) @ T_base_board
    return project(p_board_mm @ T_cam_board[:3, :3].T + T_cam_board[:3, 3], camera)


def _jacobian(pb: _ChainProblem, z: Array, sigma_px: float, steps: Sequence[float]) -> Array:
    """(rows, params) the whitened residuals' Jacobian at ``z``, by central differences
    (``steps`` of X, the board and the free parameters); the readings' columns of every
    station in one evaluation per joint (they touch disjoint rows)."""
    mask = pb.sparsity.tocsc()
    J = np.zeros((pb.n_rows, pb.n_params))
    for j, h in enumerate(steps):
        e = np.zeros(pb.n_params)
        e[j] = h
        J[:, j] = (pb.residuals(z + e, sigma_px) - pb.residuals(z - e, sigma_px)) / (2 * h)
    first = len(steps)
    for axis in range(pb.n_joints):
        e = np.zeros(pb.n_params)
        cols = first + pb.n_joints * np.arange(pb.n) + axis
        e[cols] = _STEP_READING
        d = (pb.residuals(z + e, sigma_px) - pb.residuals(z - e, sigma_px)) / (2 * _STEP_READING)
        for c in cols:
            rows = mask[:, c].nonzero()[0]
            J[rows, c] = d[rows]
    return J


@dataclass(frozen=True)
class ChainBound:
    """The Cramér-Rao bound of a chain fit: X's covariance (rotation vector rad, left
    perturbation, then translation mm) and each free parameter's 1 sigma (``free``, their
    labels), at the truth, marginal over everything else."""

    X_covariance: Array
    free: tuple[str, ...]
    sigma: Array


def chain_crb(stations: Sequence[CornerStation], readings_deg: ArrayLike,
              camera: CameraModel, nominal: Chain, X: Array, T_base_board: Array,
              truth: dict[str, float], reading_sigma_rad: float, corner_sigma_px: float,
              approach: ArrayLike | None, free: Sequence[str]) -> ChainBound:
    """The Cramér-Rao bound of :func:`fit_chain` estimating ``free`` on ``stations``: the
    inverse of the Fisher information of its whitened problem (the corners with
    ``corner_sigma_px``, the readings with ``reading_sigma_rad``, the parameters' priors) at
    the true X, board pose and parameters (``truth``, offsets from ``nominal``), the
    readings' errors at zero. What a simulation gives, to judge the fit by."""
    pb = _ChainProblem.build(stations, readings_deg, camera, nominal, X, T_base_board,
                             reading_sigma_rad, approach, free)
    z = np.zeros(pb.n_params)
    z[12:12 + len(free)] = [truth.get(name, 0.0) for name in free]
    steps = [_STEP_ROTATION] * 3 + [_STEP_MM] * 3 + [_STEP_ROTATION] * 3 + [_STEP_MM] * 3 + \
        [_STEP[name.split(".", 1)[1]] for name in free]
    J = _jacobian(pb, z, corner_sigma_px, steps)
    cov = np.linalg.pinv(J.T @ J)
    sigma = np.sqrt(np.clip(np.diag(cov)[12:12 + len(free)], 0, None))
    return ChainBound((cov[:6, :6] + cov[:6, :6].T) / 2,
                      tuple(label(nominal, n) for n in free), sigma)


@dataclass(frozen=True)
class HeadBound:
    """:class:`ChainBound` of the pan/tilt head: X's covariance and each head parameter's 1
    sigma (HEAD_PARAMETERS' units; 0 where not estimated)."""

    X_covariance: Array
    head_sigma: Array


def head_crb(stations: Sequence[CornerStation], camera: CameraModel, X: Array,
             T_base_board: Array, head: ArrayLike, reading_sigma_rad: float,
             corner_sigma_px: float, approach: Sequence[Sequence[int]] | None = None,
             estimate: Sequence[str] = HEAD_PARAMETERS) -> HeadBound:
    """:func:`chain_crb` of :func:`fit_head` at the true ``head`` (:data:`HEAD_PARAMETERS`);
    backlash only where ``approach`` is given."""
    names = [n for n in _head_estimate(estimate)
             if approach is not None or "backlash" not in n]
    offsets = np.asarray(head, float) - NOMINAL_HEAD
    truth = {n: float(offsets[HEAD_PARAMETERS.index(HEAD_NAMES[n])]) for n in names}
    bound = chain_crb(stations, _readings_of(stations), camera, IDEAL_HEAD, X, T_base_board,
                      truth, reading_sigma_rad, corner_sigma_px, approach, names)
    sigma = np.zeros(len(HEAD_PARAMETERS))
    for name, s in zip(bound.free, bound.sigma):
        sigma[HEAD_PARAMETERS.index(name)] = s
    return HeadBound(bound.X_covariance, sigma)
