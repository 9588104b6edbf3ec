"""The pan/tilt head's own parameters, estimated jointly with X and the board pose.

The ideal head turns pitch about ``e_x`` after yaw about ``e_y``, both axes through the
origin, its encoders exact. A real head's pitch axis misses the yaw axis by ``d`` along their
common normal and stands ``skew`` off square to it, each encoder reads ``q = s r`` with a scale
``s`` near 1, and each joint's output lags its motor by half its backlash ``b`` against the
way it last moved. As a chain (docs/formats.md, "Platform kinematics"):

    T_base_end = exp(S_yaw q_yaw) exp(S_pitch q_pitch)
    S_yaw:   axis e_y through 0
    S_pitch: axis (cos skew, sin skew, 0) through (0, 0, d)
    q = s (r + delta) - approach b / 2

with ``delta`` each reading's error (prior: the encoder's quantisation). What the data cannot
tell apart is held, by convention: the yaw axis is the base frame's ``e_y`` through its origin
(the board pose absorbs any other), the pitch axis's shift along and turn about the yaw axis,
and both encoder zeros (the board pose and X absorb them). The six others, ``d``, ``skew``,
both scales and both backlashes, are estimated with weak priors (a datasheet's tolerances);
one the data do not determine stays near its prior, and is reported as held.

The fit minimises the corners' reprojection error over X, the board pose, the six head
parameters and each station's two reading errors (scipy's trust-region least squares with
the Jacobian's sparsity), whitened by the corner noise the ideal head's refinement estimated
and the priors. Its covariance is the Gauss-Newton inverse at the solution.
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.camera import CameraModel, project
from mmv.calibration.geometry import (
    T_base_end_from_joints,
    homogeneous,
    invert,
    matrix_from_rotvec,
)
from mmv.calibration.stations import CornerStation
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

HEAD_PARAMETERS = ("axis_offset_mm", "axis_skew_deg", "pitch_scale", "yaw_scale",
                   "pitch_backlash_deg", "yaw_backlash_deg")
# The weak priors' 1 sigma: beyond any machined head, narrow enough to hold a parameter the
# motions do not determine. Scales as a fraction, angles in degrees.
HEAD_PRIOR_SIGMA = (20.0, 3.0, 0.02, 0.02, 1.0, 1.0)
# A parameter whose posterior sigma is more than this share of its prior's is held: the data
# say little of it.
HELD_SHARE = 0.5


@dataclass(frozen=True)
class HeadFit:
    """X, the board pose and the head's parameters, fitted together.

    Attributes
    ----------
    X : (4, 4) ``T_end_cam``.
    T_base_board : (4, 4).
    head : the six parameters of :data:`HEAD_PARAMETERS` (mm, deg, scale, scale, deg, deg).
    head_sigma : their 1 sigma, same units.
    estimated, held : the names the data determined, and those their prior held (with why).
    covariance : (6, 6) of X (rotation vector rad, left perturbation, then translation mm),
        marginal over the board, the head and the readings.
    corner_sigma_px : the corner noise the residuals estimate.
    rss : whitened residual sum of squares at the solution, and ``n_rows`` its rows.
    """

    X: Array
    T_base_board: Array
    head: Array
    head_sigma: Array
    estimated: tuple[str, ...]
    held: tuple[tuple[str, str], ...]
    covariance: Array
    corner_sigma_px: float
    rss: float
    n_rows: int
    # (6 + k, 6 + k): X (as ``covariance``) then the k head parameters of ``free``, in
    # HEAD_PARAMETERS' units (mm, deg, scale, scale, deg, deg): X's covariance with them.
    joint_covariance: Array | None = None
    free: tuple[str, ...] = ()
    whitening_px: float = 0.0  # the corner noise the residuals were whitened by (rss's)

    def T_base_end(self, pitch_deg: float, yaw_deg: float,
                   approach: Sequence[int] = (1, 1)) -> Array:
        """(4, 4) the end pose of the fitted head at readings (deg) and approach (yaw,
        pitch)."""
        return head_pose(self.head, np.radians([pitch_deg, yaw_deg]), approach)

    def chain(self) -> Chain:
        """The fitted head as a :class:`Chain` (yaw, then pitch)."""
        return head_chain(self.head)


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


def head_chain(head: ArrayLike) -> Chain:
    """The :class:`Chain` of a pan/tilt head with parameters ``head``
    (:data:`HEAD_PARAMETERS`): yaw about ``e_y`` through the origin, then pitch about
    ``(cos skew, sin skew, 0)`` through ``(0, 0, d)``."""
    d, skew_deg, s_pitch, s_yaw, b_pitch, b_yaw = (float(v) for v in np.asarray(head, float))
    skew = np.radians(skew_deg)
    return Chain((Joint("yaw", "yaw_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), s_yaw, 0.0, b_yaw),
                  Joint("pitch", "pitch_deg", (float(np.cos(skew)), float(np.sin(skew)), 0.0),
                        (0.0, 0.0, d), s_pitch, 0.0, b_pitch)))


@dataclass(frozen=True)
class _HeadProblem:
    """The head fit's least-squares problem: ``z`` = X's and the board's left perturbations
    (rotation vector rad, translation mm), the free head parameters' offsets from nominal,
    and each station's two reading errors (rad); whitened residuals of the corners, then the
    priors."""

    estimate: tuple[str, ...]
    free: tuple[int, ...]
    n: int
    n_head: int
    n_corner_rows: int
    n_params: int
    n_rows: int
    residuals: Callable[[Array, float], Array]
    unpack: Callable[[Array], tuple[Array, Array, Array, Array]]
    sparsity: Any  # scipy.sparse.lil_matrix, (rows, params) of 0/1

    @classmethod
    def build(cls, stations: Sequence[CornerStation], camera: CameraModel, X0: Array,
              B0: Array, reading_sigma_rad: float,
              approach: Sequence[Sequence[int]] | None,
              estimate: Sequence[str]) -> _HeadProblem:
        """The problem about the start ``X0``, ``B0`` and the nominal head."""
        from scipy.sparse import lil_matrix

        if any(s.encoder_rad is None for s in stations):
            raise InputError("the head's kinematics need pan/tilt stations (pitch and yaw "
                             "readings)")
        unknown = set(estimate) - set(HEAD_PARAMETERS)
        if unknown:
            raise InputError(f"unknown head parameters: {', '.join(sorted(unknown))}")
        n = len(stations)
        approach_arr = np.ones((n, 2), int) if approach is None else np.asarray(approach, int)
        if approach is None:
            estimate = [p for p in estimate if "backlash" not in p]
        free = [HEAD_PARAMETERS.index(p) for p in estimate]
        readings = np.array([s.encoder_rad for s in stations], float)
        prior_sigma = np.array(HEAD_PRIOR_SIGMA)[free]
        n_corner_rows = 2 * sum(len(s.q_px) for s in stations)
        n_head = len(free)

        def unpack(z: Array) -> tuple[Array, Array, Array, Array]:
            X = homogeneous(matrix_from_rotvec(z[0:3]) @ X0[:3, :3], X0[:3, 3] + z[3:6])
            B = homogeneous(matrix_from_rotvec(z[6:9]) @ B0[:3, :3], B0[:3, 3] + z[9:12])
            head = NOMINAL_HEAD.copy()
            head[list(free)] += z[12:12 + n_head]
            delta = z[12 + n_head:].reshape(n, 2)
            return X, B, head, delta

        p_board = np.concatenate([s.p_board_mm for s in stations])
        q_obs = np.concatenate([s.q_px for s in stations])
        sid = np.repeat(np.arange(n), [len(s.q_px) for s in stations])

        def residuals(z: Array, sigma_px: float) -> Array:
            X, B, head, delta = unpack(z)
            # Each station's T_cam_board, then every corner through one projection.
            X_inv = invert(X)
            T = np.stack([X_inv @ invert(head_pose(head, r + dl, a)) @ B
                          for r, a, dl in zip(readings, approach_arr, delta)])
            p_cam = np.einsum("kij,kj->ki", T[sid, :3, :3], p_board) + T[sid, :3, 3]
            r_corner = ((project(p_cam, camera) - q_obs) / sigma_px).ravel()
            return np.concatenate([r_corner, z[12:12 + n_head] / prior_sigma,
                                   delta.ravel() / reading_sigma_rad])

        n_params = 12 + n_head + 2 * n
        n_rows = n_corner_rows + n_head + 2 * n
        sparsity = lil_matrix((n_rows, n_params), dtype=int)
        row = 0
        for k, s in enumerate(stations):
            m = 2 * len(s.q_px)
            sparsity[row:row + m, :12 + n_head] = 1
            sparsity[row:row + m, 12 + n_head + 2 * k:12 + n_head + 2 * k + 2] = 1
            row += m
        for j in range(n_head + 2 * n):
            sparsity[row + j, 12 + j] = 1
        return cls(tuple(estimate), tuple(free), n, n_head, n_corner_rows, n_params, n_rows,
                   residuals, unpack, sparsity)


def fit_head(stations: Sequence[CornerStation], camera: CameraModel, X0: Array, B0: Array,
             reading_sigma_rad: float, corner_sigma_px: float,
             approach: Sequence[Sequence[int]] | None = None,
             estimate: Sequence[str] = HEAD_PARAMETERS,
             noise_from_residuals: bool = True) -> HeadFit:
    """Fit X, the board pose, the head (``estimate``; the others at their nominal values)
    and every reading's error to the corners of pan/tilt ``stations``.

    Parameters
    ----------
    stations : pan/tilt stations (``encoder_rad`` given).
    camera : the intrinsics.
    X0, B0 : (4, 4) the start: the ideal head's X and ``T_base_board`` (refine's).
    reading_sigma_rad : each reading's prior 1 sigma (the encoder's quantisation).
    corner_sigma_px : the corner noise the residuals are whitened by at the start.
    approach : per station (yaw sign, pitch sign); None: all +1, and no backlash estimated.
    estimate : the head parameters to estimate.
    noise_from_residuals : whiten by the corner noise the residuals estimate (solving again
        where it differs from ``corner_sigma_px`` by more than NOISE_TOLERANCE); False keeps
        ``corner_sigma_px``, as for two fits whose residual sums are compared.
    """
    from scipy.optimize import least_squares

    pb = _HeadProblem.build(stations, camera, X0, B0, reading_sigma_rad, approach, estimate)
    estimate, free, n_head = pb.estimate, pb.free, pb.n_head
    n_corner_rows, n_params, n_rows = pb.n_corner_rows, pb.n_params, pb.n_rows
    residuals, unpack, sparsity = pb.residuals, pb.unpack, pb.sparsity
    # Whitened by the corner noise given; where the residuals estimate another (the ideal
    # head's refinement that started it absorbed the head's misfit into its noise), solved
    # again whitened by theirs, from where the last solve ended.
    sigma = float(corner_sigma_px)
    z0 = np.zeros(n_params)
    dof = max(n_corner_rows - 12, 1)  # the readings' and head's rows are their priors'
    for _ in range(NOISE_PASSES):
        used = sigma  # what this solve, its rss and its covariance are whitened by
        sol = least_squares(residuals, z0, args=(sigma,), jac_sparsity=sparsity,
                            method="trf", x_scale="jac", xtol=1e-8, ftol=1e-8, gtol=1e-8,
                            max_nfev=400)
        if not np.all(np.isfinite(sol.x)):
            raise GeometryError("the head's fit did not converge")
        r_corner = sol.fun[:n_corner_rows] * used
        sigma_est = max(float(np.sqrt(np.sum(r_corner**2) / dof)), 1e-6)
        if not noise_from_residuals or abs(sigma_est / sigma - 1) < NOISE_TOLERANCE:
            break
        sigma, z0 = sigma_est, sol.x
    X, B, head, _ = unpack(sol.x)
    J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    cov = np.linalg.pinv(J.T @ J)
    cov = (cov + cov.T) / 2  # pinv's rounding leaves it a few ulps off symmetric
    head_sigma = np.zeros(6)
    head_sigma[list(free)] = np.sqrt(np.clip(np.diag(cov)[12:12 + n_head], 0, None))
    estimated, held = [], []
    for k, name in zip(free, estimate):
        if head_sigma[k] > HELD_SHARE * HEAD_PRIOR_SIGMA[k]:
            held.append((name, "the motions do not determine it: its prior holds it"))
        else:
            estimated.append(name)
    for k, name in enumerate(HEAD_PARAMETERS):
        if k not in free:
            held.append((name, "not estimated (no approach recorded)" if "backlash" in name
                         else "not asked for"))
    # X's covariance in the convention of the refinement: rotation vector then translation.
    X_cov = cov[:6, :6]
    keep = np.r_[0:6, 12:12 + n_head]
    return HeadFit(X, B, head, head_sigma, tuple(estimated), tuple(held), X_cov, sigma_est,
                   float(np.sum(sol.fun**2)), n_rows, cov[np.ix_(keep, keep)], tuple(estimate),
                   used)



# The head's parameters earn their place when the ideal head's fit is this unlikely against
# them (the likelihood-ratio test of the nested models on the whitened residuals).
HEAD_CHOICE_P = 1e-3


@dataclass(frozen=True)
class HeadChoice:
    """The ideal head against the fitted one, on the same stations and the same residuals.

    ``statistic`` is the drop in the whitened residual sum of squares the head's parameters
    bring, chi-square on ``dof`` (the parameters estimated) under the ideal head; ``p`` its
    tail. ``chosen`` is the fit the data ask for: the head's when ``p < HEAD_CHOICE_P``.
    """

    ideal: HeadFit
    head: HeadFit
    statistic: float
    dof: int
    p: float

    @property
    def head_chosen(self) -> bool:
        """Whether the head's parameters earned their place."""
        return self.dof > 0 and self.p < HEAD_CHOICE_P

    @property
    def chosen(self) -> HeadFit:
        """The fit the data ask for."""
        return self.head if self.head_chosen else self.ideal


def choose_head(stations: Sequence[CornerStation], camera: CameraModel, X0: Array, B0: Array,
                reading_sigma_rad: float, corner_sigma_px: float,
                approach: Sequence[Sequence[int]] | None = None) -> HeadChoice:
    """Fit the ideal head and the head with its parameters (:func:`fit_head`), and test the
    one against the other. Both are whitened by the head fit's corner noise, so that their
    residual sums compare: the ideal head's misfit shows as its excess, not as its noise."""
    from mmv.calibration.chi2 import chi2_sf

    head = fit_head(stations, camera, X0, B0, reading_sigma_rad, corner_sigma_px, approach)
    ideal = fit_head(stations, camera, X0, B0, reading_sigma_rad, head.whitening_px, approach,
                     estimate=(), noise_from_residuals=False)
    # Both sums whitened by the one corner noise: the head fit's.
    rss_ideal, rss_head = ideal.rss, head.rss
    dof = len(head.estimated) + sum(1 for _, why in head.held if "prior holds" in why)
    statistic = max(rss_ideal - rss_head, 0.0)
    p = float(chi2_sf(dof, statistic)) if dof > 0 else 1.0
    return HeadChoice(ideal, head, float(statistic), dof, p)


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


# Central-difference steps of the head problem's parameters: rotation (rad), translation
# (mm), then each head parameter in its unit (mm, deg, scale, scale, deg, deg); readings rad.
_STEP_ROTATION, _STEP_MM, _STEP_READING = 1e-7, 1e-5, 1e-7
_STEP_HEAD = (1e-5, 1e-6, 1e-8, 1e-8, 1e-6, 1e-6)


def _jacobian(pb: _HeadProblem, z: Array, sigma_px: float) -> Array:
    """(rows, params) the whitened residuals' Jacobian at ``z``, by central differences; the
    readings' columns of every station in two evaluations (they touch disjoint rows)."""
    mask = pb.sparsity.tocsc()
    J = np.zeros((pb.n_rows, pb.n_params))
    steps = [_STEP_ROTATION] * 3 + [_STEP_MM] * 3 + [_STEP_ROTATION] * 3 + [_STEP_MM] * 3 + \
        [_STEP_HEAD[k] for k in pb.free]
    for j, h in enumerate(steps):
        e = np.zeros(pb.n_params)
        e[j] = h
        J[:, j] = (pb.residuals(z + e, sigma_px) - pb.residuals(z - e, sigma_px)) / (2 * h)
    first = 12 + pb.n_head
    for axis in range(2):
        e = np.zeros(pb.n_params)
        cols = first + 2 * np.arange(pb.n) + axis
        e[cols] = _STEP_READING
        d = (pb.residuals(z + e, sigma_px) - pb.residuals(z - e, sigma_px)) / (2 * _STEP_READING)
        for c in cols:
            rows = mask[:, c].nonzero()[0]
            J[rows, c] = d[rows]
    return J


@dataclass(frozen=True)
class HeadBound:
    """The Cramér-Rao bound of the head fit: X's covariance (rotation vector rad, left
    perturbation, then translation mm) and each head parameter's 1 sigma (HEAD_PARAMETERS'
    units; 0 where not estimated), at the truth, marginal over everything else."""

    X_covariance: Array
    head_sigma: Array


def head_crb(stations: Sequence[CornerStation], camera: CameraModel, X: Array,
             T_base_board: Array, head: ArrayLike, reading_sigma_rad: float,
             corner_sigma_px: float, approach: Sequence[Sequence[int]] | None = None,
             estimate: Sequence[str] = HEAD_PARAMETERS) -> HeadBound:
    """The Cramér-Rao bound of :func:`fit_head` on ``stations``: the inverse of the Fisher
    information of its whitened problem (the corners with ``corner_sigma_px``, the readings
    with ``reading_sigma_rad``, the head's weak priors) at the true X, board pose and
    ``head``, the readings' errors at zero. What a simulation gives, to judge the fit by."""
    pb = _HeadProblem.build(stations, camera, X, T_base_board, reading_sigma_rad, approach,
                            estimate)
    z = np.zeros(pb.n_params)
    free = list(pb.free)
    z[12:12 + pb.n_head] = np.asarray(head, float)[free] - NOMINAL_HEAD[free]
    J = _jacobian(pb, z, corner_sigma_px)
    cov = np.linalg.pinv(J.T @ J)
    head_sigma = np.zeros(len(HEAD_PARAMETERS))
    head_sigma[free] = np.sqrt(np.clip(np.diag(cov)[12:12 + pb.n_head], 0, None))
    return HeadBound((cov[:6, :6] + cov[:6, :6].T) / 2, head_sigma)
