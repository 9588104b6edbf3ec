"""Joint MAP refinement of the hand-eye transform over every corner of every station.

The paper stops at linear least squares (``docs/method.md``, "Beyond the paper"). This module
solves the statistically right problem: one maximum a posteriori estimate of

- ``X = T_end_cam`` (6 unknowns),
- ``T_base_board`` (6 unknowns; the board does not move during a session),
- each station's true joint angles (pitch, yaw), or, for ``end_pose`` stations of other robots,
  a 6-DOF correction of the measured ``T_base_end``,

from the residuals

- ``(q_ij(params) - q_obs_ij) / sigma`` for every corner j of station i, with
  ``q_ij = project(inv(X) @ inv(T_base_end_i) @ T_base_board @ p_board_j)`` through the camera
  model with its lens distortion, ``sigma`` the corner noise (estimated from the data);
- ``(theta_i - theta_encoder_i) / sigma_theta`` per joint angle, with
  ``sigma_theta = sqrt(delta^2 / 12 + motion_precision^2)``: a reading quantised to ``delta`` is
  uniform within +- delta/2; for ``end_pose`` stations ``xi_i / (sigma_rot, sigma_t)``.

Parametrisation (also of the covariance): rotations are perturbed on the LEFT,
``R = Exp(omega) @ R_ref`` (``omega`` a rotation vector in rad, expressed in the frame the
rotation maps into: ``end`` for X, ``base`` for the board and the end poses), translations
additively in mm. Conventions: ``docs/conventions.md``.

The parts: the data (:mod:`mmv.calibration.stations`), the residuals and their Jacobian
(:mod:`mmv.calibration.map_problem`), the screening and the linear start
(:mod:`mmv.calibration.screening`), the noise levels (:mod:`mmv.calibration.noise_levels`);
this module solves, rejects, and gives X's covariance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.calibration.checks import check_hand_eye, check_input_poses, check_motions_turn
from mmv.calibration.chi2 import chi2_isf, chi2_sf
from mmv.calibration.geometry import (
    invert,
)
from mmv.calibration.map_problem import (
    HUBER_FLOOR_PX,
    SIGMA_FLOOR_PX,
    MapProblem,
    huber_thresholds,
    map_cost,
)
from mmv.calibration.noise_levels import (
    Levels,
    estimate_levels,
    fold_steps,
    level_uncertainty,
)
from mmv.calibration.results import HandEyeResult, JointMisfit, RefineResult, RobotNoise, StationFit
from mmv.calibration.robust_lsq import huber_weights, robust_least_squares
from mmv.calibration.screening import board_from, linear_start, pnp_sigma_px, screen_stations
from mmv.calibration.stations import CornerStation, JointPrior, Rejection
from mmv.errors import GeometryError, ModelMisfitError

Array = NDArray[np.float64]

# After the refinement: a joint angle this many prior sigmas from its reading is a slip; a
# station whose corner chi-square has a Bonferroni-corrected p below this is an outlier.
ANGLE_REJECT_SIGMAS = 5.0
CORNER_REJECT_P = 1e-3
# ... and whose RMS is also this many times the corner sigma: the chi-square alone flags the
# small systematic errors of real detectors (a few hundredths of a pixel), which are data.
# At 3x, a clean rendered session (make demo's) lost a good station at 3.0x its noise; a
# blurred board in the benchmark stands at 10x.
CORNER_REJECT_RATIO = 4.0


@dataclass(frozen=True)
class _Solution:
    problem: MapProblem
    z: Array
    sigma_px: float
    r: Array  # whitened residuals, at z
    J: Array  # whitened, at z
    covariance: Array  # full inverse of J^T J
    leverage: Array  # hat-matrix diagonal per row
    cost: float
    levels: Levels | None = None  # the estimated noise levels, where the robot's are

    @property
    def corner_residuals_px(self) -> Array:
        """(P, 2) reprojection errors at ``z``, pixels: the whitened ``r`` held here, not
        evaluated again."""
        n = self.problem.n_corner_rows
        return (self.r[:n] * self.sigma_px).reshape(-1, 2)


def _solve_fixed_sigma(problem: MapProblem, z0: Array, sigma_px: float) -> Array:
    """The MAP estimate for a given corner sigma (Levenberg-Marquardt on the Huber cost)."""
    # The analytic Jacobian is assembled dense: the problem has at most a few hundred
    # unknowns, where a dense QR step is both faster and more precise than an iterative one
    # on a sparse matrix; ``MapProblem.sparsity`` documents the block structure.
    return robust_least_squares(lambda z: problem.evaluate(z, sigma_px), z0,
                                huber_thresholds(problem, sigma_px))


def _linearise(problem: MapProblem, z: Array, sigma_px: float) -> _Solution:
    """Jacobian, covariance ``inv(J^T J)`` and hat-matrix diagonal at ``z``."""
    r, J = problem.evaluate(z, sigma_px)
    assert J is not None  # asked for
    _check_finite(J)
    # Through the SVD of J rather than inverting J^T J: the common joint-angle offset is fixed
    # by the priors alone, so J^T J can be far worse conditioned than J.
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    if s[-1] <= 1e-12 * s[0]:
        raise GeometryError(_NOT_DETERMINED)
    C = (Vt.T / s**2) @ Vt
    # The hat matrix J C J^T is U U^T: its diagonal is the rows' squared norms of U.
    leverage = np.einsum("ij,ij->i", U, U)
    return _Solution(problem, z, sigma_px, r, J, C, leverage, map_cost(problem, z, sigma_px, r))


_NOT_DETERMINED = ("the refinement is not determined: the stations must turn about two "
                   "different axes (pitch and yaw) with the board in view")


def _check_finite(J: Array) -> None:
    if not np.all(np.isfinite(J)):
        raise GeometryError("refine returned no valid result (the solve diverged to NaN or "
                            "inf): try method lm or park to see whether the linear solvers "
                            "agree")


def _sigma_at(problem: MapProblem, z: Array, sigma_px: float) -> float:
    """Corner sigma ``sqrt(sum r^2 / (N - trace H_corners))`` at ``z``, pixels.

    ``trace H_corners``, the corner rows' share of the hat matrix (their leverage), comes
    from the normal equations, ``trace((J^T J)^-1 Jc^T Jc)``, in columns scaled to unit norm,
    not from an SVD of ``J`` (a tenth of the time): the trace does not change with that
    scaling, which leaves ``J^T J`` conditioned as the problem is, not as its units are
    (about 4e5 on the pan/tilt sessions, where it agrees with the SVD's leverage to 1e-14
    relative). Where ``J^T J`` is conditioned beyond NORMAL_COND_LIMIT the SVD takes over,
    and refuses a problem that is not determined.
    """
    r, J = problem.evaluate(z, sigma_px)
    assert J is not None  # asked for
    _check_finite(J)
    n = problem.n_corner_rows
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    Js = J / norms
    corner_normal = Js[:n].T @ Js[:n]
    normal = corner_normal + Js[n:].T @ Js[n:]
    if np.linalg.cond(normal) <= NORMAL_COND_LIMIT:
        trace = float(np.trace(np.linalg.solve(normal, corner_normal)))
    else:
        trace = float(_linearise(problem, z, sigma_px).leverage[:n].sum())
    r_px = r[:n] * sigma_px
    return float(np.sqrt(r_px @ r_px / max(n - trace, 1.0)))


# The normal equations keep about 16 - log10(cond) digits: beyond this condition the corner
# sigma's trace comes from the SVD of J instead.
NORMAL_COND_LIMIT = 1e8


def robot_noise(sol: _Solution, start: JointPrior) -> RobotNoise | None:
    """The robot's noise levels the refinement estimated, with their spread.

    The spread is the curvature's (:func:`mmv.calibration.noise_levels.level_uncertainty`,
    delta method from log sigma); where that is not determined, the spread of a variance
    estimated on ``f`` degrees of freedom (the rows' redundancy plus the prior's rows),
    ``1 / sqrt(2 f)`` relative.
    """
    pb = sol.problem
    if not pb.is_pose.any():
        return None
    rot, trans = np.degrees(pb.prior.rotation_rad), pb.prior.translation_mm
    lv = sol.levels
    if lv is not None and lv.phi_covariance is not None:
        rel = np.sqrt(np.diag(lv.phi_covariance))[1:3]
    else:
        h = sol.leverage[pb.n_corner_rows:]
        offsets = np.concatenate([[0], np.cumsum(np.where(pb.is_pose, 6, 2))[:-1]])
        rows6 = offsets[pb.is_pose][:, None] + np.arange(6)[None, :]
        rel = np.array([1 / np.sqrt(2 * (float(np.sum(1.0 - h[rows6[:, k].ravel()]))
                                         + VCE_PRIOR_ROWS))
                        for k in (slice(0, 3), slice(3, 6))])
    field = (float(np.degrees(pb.prior.field_rotation_rad)),
             float(pb.prior.field_translation_mm)) if pb.n_field else (None, None)
    return RobotNoise(float(rot), float(trans), float(rot * rel[0]), float(trans * rel[1]),
                      float(np.degrees(start.rotation_rad)), float(start.translation_mm), *field)


# The user's figure of the robot's precision counts as this many rows (an inverse-gamma
# hyperprior) against the images' evidence when the noise is estimated: enough to keep a
# poorly seen level off zero, too little to hold the estimate near a figure that is off
# (users seldom know theirs; on simulated arms started 3x off, 6 rows left the rotation noise
# 1.5-2x high and X's rotation worse than Park's, 1 row within 15%).
VCE_PRIOR_ROWS = 1.0
VCE_ITERATIONS = 30
# The restricted likelihood is maximised on the problem linearised at the MAP solution; the
# MAP is re-solved at the new levels and linearised again until no level moves by more than
# LEVELS_TOLERANCE (relative), at most LEVELS_ITERATIONS times.
LEVELS_ITERATIONS = 12
LEVELS_TOLERANCE = 1e-3
# The pose-correlated error field (mmv.calibration.map_problem) is modelled from this many
# end-pose stations on: its 18 unknowns need a spread of flange positions to be told apart
# from X and the board. Its levels start at the robot's figures.
FIELD_MIN_STATIONS = 6


def with_field(prior: JointPrior, stations: Sequence[CornerStation]) -> JointPrior:
    """``prior`` with the error field where enough end-pose stations model it, its levels
    starting at the robot's figures (kept where the prior already gives them)."""
    if prior.field or sum(s.end_pose is not None for s in stations) < FIELD_MIN_STATIONS:
        return prior
    return replace(prior, field_rotation_rad=prior.rotation_rad,
                   field_translation_mm=prior.translation_mm)


def _solve(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
           X0: Array, B0: Array, T_be0: Sequence[Array] | None, sigma0_px: float,
           fixed_sigma_px: float | None, estimate_pose_noise: bool = True) -> _Solution:
    """Solve, re-estimate the noise levels from the residuals, and again until they settle.

    The corner sigma and, for end-pose stations, the robot's rotation and translation noise
    are variance components. With end-pose stations all three are the restricted maximum
    likelihood of the linearised problem (:mod:`mmv.calibration.noise_levels`, whose
    docstring says why the likelihood and not fixed-point re-estimates), re-linearised at
    each new MAP solution until they settle; their uncertainty is carried into X's. With
    joint-angle stations only, whose prior is the encoders' known quantisation, the corner
    sigma alone is re-estimated, ``sqrt(sum r^2 / (N - trace H))``, until it moves by less
    than 0.1%.
    """
    ends = list(T_be0) if T_be0 is not None else [s.T_base_end for s in stations]
    if estimate_pose_noise and any(s.end_pose is not None for s in stations):
        return _solve_levels(stations, camera, prior, X0, B0, ends, sigma0_px,
                             fixed_sigma_px)
    sigma = fixed_sigma_px if fixed_sigma_px is not None else sigma0_px
    X, B = X0, B0
    for _ in range(VCE_ITERATIONS):
        # Re-referencing at the current poses keeps the rotation vectors small and makes the
        # final Jacobian the left perturbation about the solution.
        problem = MapProblem(stations, camera, prior, X, B)
        z = _solve_fixed_sigma(problem, problem.z_from(X, B, ends), sigma)
        X, B, ends = problem.poses(z)
        if fixed_sigma_px is not None:
            break
        # The hat matrix does not depend on the reference the rotations are perturbed
        # about: the estimate is taken at the solve's own.
        new_sigma = max(_sigma_at(problem, z, sigma), SIGMA_FLOOR_PX)
        settled = abs(new_sigma - sigma) <= 1e-3 * sigma
        sigma = new_sigma
        if settled:
            break
    problem = MapProblem(stations, camera, prior, X, B)
    return _linearise(problem, problem.z_from(X, B, ends), sigma)


def _solve_levels(stations: Sequence[CornerStation], camera: CameraModel, prior: JointPrior,
                  X: Array, B: Array, ends: list[Array], sigma0_px: float,
                  fixed_sigma_px: float | None) -> _Solution:
    """The MAP solve with the corner and robot noise levels (and the error field's, where it
    is modelled: :func:`with_field`) at their REML estimate."""
    prior = with_field(prior, stations)
    figures = np.array([fixed_sigma_px if fixed_sigma_px is not None else sigma0_px,
                        prior.rotation_rad, prior.translation_mm] +
                       ([prior.field_rotation_rad, prior.field_translation_mm]
                        if prior.field else []))
    free = (fixed_sigma_px is None,) + (True,) * (len(figures) - 1)
    levels = figures.copy()
    field: Array | None = None

    def at(lv: Array) -> JointPrior:
        fields = dict(field_rotation_rad=float(lv[3]),
                      field_translation_mm=float(lv[4])) if len(lv) > 3 else {}
        return replace(prior, rotation_rad=float(lv[1]), translation_mm=float(lv[2]), **fields)

    def solved(lv: Array) -> tuple[MapProblem, Array]:
        # Solved at the levels, then re-referenced at the solution (the field carried over).
        nonlocal X, B, ends, field
        problem = MapProblem(stations, camera, at(lv), X, B)
        z = _solve_fixed_sigma(problem, problem.z_from(X, B, ends, field), lv[0])
        X, B, ends = problem.poses(z)
        field = problem.field_of(z)
        problem = MapProblem(stations, camera, at(lv), X, B)
        return problem, problem.z_from(X, B, ends, field)

    for _ in range(LEVELS_ITERATIONS):
        problem, z = solved(levels)
        rows = problem.linearised_rows(z, levels[0])
        new = estimate_levels(rows, levels, figures, free, SIGMA_FLOOR_PX, VCE_PRIOR_ROWS)
        settled = bool(np.all(np.abs(np.log(new / levels)) <= LEVELS_TOLERANCE))
        levels = new
        if settled:
            break
    problem, z = solved(levels)
    sol = _linearise(problem, z, levels[0])
    uncertainty = level_uncertainty(problem.linearised_rows(z, levels[0]), levels, figures,
                                    free, VCE_PRIOR_ROWS)
    return replace(sol, levels=uncertainty)


def _worst_station(sol: _Solution) -> tuple[int, str, float] | None:
    """The station that stands out most, as (index, reason, severity), or None.

    Two tests: a joint angle more than ANGLE_REJECT_SIGMAS prior sigmas from its reading
    (a slip between encoder and camera), and the corner chi-square ``sum (r / sigma)^2`` on
    ``2M - leverage`` degrees of freedom with a Bonferroni-corrected p below CORNER_REJECT_P
    and an RMS above CORNER_REJECT_RATIO sigma (a blurred or misdetected board). Severity > 1
    means rejected.
    """
    pb = sol.problem
    n = len(pb.stations)
    r_px = sol.corner_residuals_px
    rss = np.bincount(pb.sid, np.sum(r_px**2, axis=1), minlength=n)
    counts = np.bincount(pb.sid, minlength=n)
    lev = np.bincount(np.repeat(pb.sid, 2), sol.leverage[: pb.n_corner_rows], minlength=n)
    prior_r = sol.r[pb.n_corner_rows:]
    worst: tuple[int, str, float] | None = None
    start = 0
    for i in range(n):
        size = 6 if pb.is_pose[i] else 2
        z_prior = prior_r[start:start + size]
        start += size
        dof = max(2 * counts[i] - lev[i], 1.0)
        stat = rss[i] / sol.sigma_px**2
        rms = float(np.sqrt(rss[i] / counts[i]))
        ratio = rms / sol.sigma_px / CORNER_REJECT_RATIO
        candidates: list[tuple[float, str]] = []
        # The corner test's severity is at most its RMS ratio: at or below 1 it cannot
        # reject, and its chi-square quantile (a bisection) is not needed.
        if ratio > 1:
            limit = chi2_isf(dof, CORNER_REJECT_P / n)
            candidates.append((min(stat / limit, ratio),
                               f"corner residual RMS {rms:.3f} px is {rms / sol.sigma_px:.1f}x "
                               f"the corner noise {sol.sigma_px:.3f} px (chi-square {stat:.0f} "
                               f"on {dof:.0f} dof, p = {chi2_sf(dof, stat):.1e}): a blurred or "
                               "misdetected board"))
        if pb.is_pose[i]:
            z6 = float(np.sqrt(np.sum(z_prior**2)))
            candidates.append((z6 / ANGLE_REJECT_SIGMAS / np.sqrt(2),
                               f"the end pose moved {z6:.1f} sigma from the robot's reading "
                               "to fit the image: the camera moved by other than the robot "
                               "says"))
        else:
            j = int(np.argmax(np.abs(z_prior)))
            name = ("pitch", "yaw")[j]
            d_deg = np.degrees(z_prior[j] * pb.prior.angle_rad)
            candidates.append((abs(z_prior[j]) / ANGLE_REJECT_SIGMAS,
                               f"{name} moved {d_deg:+.4f} deg from its encoder reading "
                               f"({abs(z_prior[j]):.1f} sigma of the encoder prior "
                               f"{np.degrees(pb.prior.angle_rad):.4f} deg) to fit the image: "
                               "a slip between encoder and camera"))
        severity, reason = max(candidates, key=lambda c: c[0])
        if severity > 1 and (worst is None or severity > worst[2]):
            worst = (i, reason, float(severity))
    return worst


def refine_hand_eye(stations: Sequence[CornerStation], camera: CameraModel,
                    prior: JointPrior, *, screen: bool = True, reject: bool = True,
                    corner_sigma_px: float | None = None,
                    start: HandEyeResult | None = None) -> RefineResult:
    """The joint MAP refinement of X (module docstring), with outlier screening.

    Parameters
    ----------
    stations : every station with detected corners (any group, any number per group).
    camera : intrinsics with distortion.
    prior : the joint-angle (or end-pose) prior.
    screen : reject groups whose motion angles disagree beyond the encoder and PnP noise.
    reject : after solving, drop the station that stands out most, re-solve, repeat.
    corner_sigma_px : fix the corner noise instead of estimating it from the residuals.
    start : a linear solution to start from; default bm, else lm, else park.

    Returns
    -------
    RefineResult; every left-out group and station is in ``rejections`` with its reason.
    """
    stations = list(stations)
    if len(stations) < 3:
        raise GeometryError(f"refine needs at least 3 stations with the board found, got "
                            f"{len(stations)}")
    _check_stations(stations)
    sigma0 = corner_sigma_px if corner_sigma_px is not None else \
        max(pnp_sigma_px(stations, camera), SIGMA_FLOOR_PX)
    rejections: list[Rejection] = []
    if screen:
        rejections += screen_stations(stations, camera, prior, max(sigma0, HUBER_FLOOR_PX))
        dropped = {r.group for r in rejections}
        if len(dropped) < len({s.group for s in stations}):
            stations = [s for s in stations if s.group not in dropped]
        else:
            # Rejecting everything would reject the data, not the outliers: keep all and let
            # the residual tests speak.
            rejections = []
    if start is not None:
        X0, start_method = check_hand_eye(start.X, start.method), start.method
    else:
        X0, start_method = linear_start(stations, prior.screen_delta_rad)
    B0 = board_from(stations, X0)
    sol = _solve(stations, camera, prior, X0, B0, None, sigma0, corner_sigma_px)
    max_drop = int(len(stations) * MAX_REJECTED_SHARE)
    while reject:
        worst = _worst_station(sol)
        if worst is None:
            break
        if max_drop == 0:
            raise ModelMisfitError(_disagreement(sol, rejections, len(stations) + sum(
                r.station is not None for r in rejections)))
        i, reason, _ = worst
        st = stations[i]
        rejections.append(Rejection(st.group, st.station, "residuals", reason))
        X, B, ends = sol.problem.poses(sol.z)
        stations = stations[:i] + stations[i + 1:]
        sol = _solve(stations, camera, prior, X, B, ends[:i] + ends[i + 1:],
                     sol.sigma_px, corner_sigma_px)
        max_drop -= 1
    result = _result(sol, start_method, rejections, prior)
    check_hand_eye(result.X, "refine")
    return result


# More than this share of the stations standing out is a disagreement between the data and
# the noise model, not outliers: the refinement stops and says so instead of dropping them.
MAX_REJECTED_SHARE = 0.2


def _disagreement(sol: _Solution, rejections: list[Rejection], n_stations: int) -> str:
    """The message of a refinement that would reject more than MAX_REJECTED_SHARE."""
    pb = sol.problem
    r_px = sol.corner_residuals_px
    n = len(pb.stations)
    rms = np.sqrt(np.bincount(pb.sid, np.sum(r_px**2, axis=1), minlength=n) /
                  np.bincount(pb.sid, minlength=n))
    prior_r = sol.r[pb.n_corner_rows:]
    sizes = np.where(pb.is_pose, 6, 2)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    moved = [float(np.sqrt(np.sum(prior_r[a:a + k] ** 2))) for a, k in zip(starts, sizes)]
    table = ", ".join(f"g{s.group}s{s.station} {rms[i]:.2f} px/{moved[i]:.1f} sigma"
                      for i, s in enumerate(pb.stations))
    dropped = "; ".join(f"group {r.group} station {r.station}: {r.reason}"
                        for r in rejections if r.station is not None)
    return (f"refine: more than {MAX_REJECTED_SHARE:.0%} of the {n_stations} stations stand out "
            f"against the noise model (corner noise {sol.sigma_px:.3f} px), so the data and the "
            "model disagree and none is dropped"
            + (f" (already: {dropped})" if dropped else "") +
            f". Per station, corner residual RMS / how far the end pose moved from its "
            f"reading: {table}. " + (
                "Check the robot's pose readings (and platform.rotation_precision_deg, "
                "translation_precision_mm, the starting figures), or try method park"
                if pb.is_pose.any() else
                "Check the encoders for slips and platform.encoder_resolution_deg, and the "
                "head itself (axes that miss each other or stand off square, encoder scales, "
                "backlash: many stations off by a little says that), or try method bm"))


def _check_stations(stations: Sequence[CornerStation]) -> None:
    """GeometryError naming the first station whose poses or corners are unusable."""
    def named():
        for s in stations:
            yield f"group {s.group} station {s.station} T_base_end", s.T_base_end
            yield f"group {s.group} station {s.station} T_cam_board", s.T_cam_board

    check_input_poses(named(), "refine")
    for s in stations:
        if not np.all(np.isfinite(s.q_px)):
            raise GeometryError(f"refine: group {s.group} station {s.station}: the corners "
                                "q_px are not finite (NaN or inf): check that station's "
                                "detection")
    check_motions_turn([s.T_base_end for s in stations], "refine")


def _result(sol: _Solution, start_method: str, rejections: list[Rejection],
            start: JointPrior) -> RefineResult:
    pb = sol.problem
    X, B, ends = pb.poses(sol.z)
    r_px = sol.corner_residuals_px
    n = len(pb.stations)
    rms = np.sqrt(np.bincount(pb.sid, np.sum(r_px**2, axis=1), minlength=n) /
                  np.bincount(pb.sid, minlength=n))
    fits = tuple(
        StationFit(s.group, s.station, float(rms[i]),
                   None if pb.is_pose[i] else sol.z[pb.col0[i]:pb.col0[i] + 2].copy(), ends[i])
        for i, s in enumerate(pb.stations))
    # The noise levels are estimates too: their uncertainty moves X along G = dX/dphi.
    model = sol.covariance[:6, :6].copy()
    if sol.levels is not None:
        model = model + sol.levels.x_covariance()
    inflation = covariance_inflation(model, station_jackknife(sol), n)
    cov = model * inflation
    sd = np.sqrt(np.diag(cov))
    return RefineResult(X, B, cov, np.degrees(sd[:3]), sd[3:], sol.sigma_px, fits,
                        start_method, tuple(rejections), sol.cost, robot_noise(sol, start),
                        model, inflation, joint_misfit(sol))


def joint_misfit(sol: _Solution) -> JointMisfit | None:
    """The chi-square of the pan/tilt stations' joint corrections against their prior
    (:class:`~mmv.calibration.results.JointMisfit`); None without pan/tilt stations or
    without redundancy."""
    pb = sol.problem
    sizes = np.where(pb.is_pose, 6, 2)
    starts = pb.n_corner_rows + np.concatenate([[0], np.cumsum(sizes)[:-1]])
    rows = np.concatenate([np.arange(a, a + 2) for a, pose in zip(starts, pb.is_pose)
                           if not pose] or [np.zeros(0, dtype=np.int64)]).astype(np.int64)
    if not len(rows):
        return None
    dof = float(np.sum(1.0 - sol.leverage[rows]))
    if dof <= 1.0:
        return None
    rss = float(np.sum(sol.r[rows] ** 2))
    return JointMisfit(rss / dof, dof, float(chi2_sf(dof, rss)))


def station_jackknife(sol: _Solution) -> Array | None:
    """(6, 6) covariance of X from its leave-one-station-out solutions, linearised.

    Without station i (its corner and prior rows, and its own pose unknowns) one Gauss-Newton
    step from the solution moves the rest by ``N_i^-1 (J_i^T r_i - g)``, ``N_i = J^T J -
    J_i^T J_i`` over the remaining columns (``g = J^T r``, zero at the solution): exact for a
    linear problem, and cheap. The jackknife
    ``(n - 1) / n * sum (d_i - mean)^2`` of X's part ``d_i`` holds whatever the noise within
    a view is (corner errors alike in one image, a board not flat): only the stations need
    be independent. Where the noise levels were estimated (end-pose stations), each fold
    estimates them again without its station (:func:`mmv.calibration.noise_levels.fold_steps`),
    as the actual leave-one-out solve does: on few stations they move with the data, and X
    with them. None below 4 stations or when a solve without one is not determined.
    """
    pb = sol.problem
    n = len(pb.stations)
    if n < 4:
        return None
    lv = sol.levels
    if lv is not None and lv.figures is not None:
        try:
            d = fold_steps(pb.linearised_rows(sol.z, sol.sigma_px), lv.sigmas, lv.figures,
                           lv.free, SIGMA_FLOOR_PX, VCE_PRIOR_ROWS)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(d)):
            return None
        dev = d - d.mean(axis=0)
        return (n - 1) / n * dev.T @ dev
    r = sol.r
    # The solution is stationary for the Huber cost, not for plain least squares: with the
    # Huber weights at the solution (its iteratively reweighted form) the gradient vanishes.
    w = np.sqrt(huber_weights(r, huber_thresholds(pb, sol.sigma_px)))
    r, J = r * w, sol.J * w[:, None]
    N = J.T @ J
    g = J.T @ r
    sizes = np.where(pb.is_pose, 6, 2)
    prior0 = pb.n_corner_rows + np.concatenate([[0], np.cumsum(sizes)[:-1]])
    corner_rows = np.repeat(pb.sid, 2)
    d = []
    for i in range(n):
        rows = np.concatenate([np.flatnonzero(corner_rows == i),
                               np.arange(prior0[i], prior0[i] + sizes[i])])
        keep = np.ones(pb.n_params, bool)
        keep[pb.col0[i]:pb.col0[i] + sizes[i]] = False
        Ji = J[np.ix_(rows, keep)]
        Ni = N[np.ix_(keep, keep)] - Ji.T @ Ji
        try:
            step = np.linalg.solve(Ni, Ji.T @ r[rows] - g[keep])
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        d.append(step[:6])  # X's unknowns come first, before any station's
    d = np.array(d)
    dev = d - d.mean(axis=0)
    return (n - 1) / n * dev.T @ dev


# The stations' scatter widens the model covariance when the jackknife's mean variance ratio
# exceeds 1 by more than this many of its own standard errors (sqrt(2 / (n - 1)) for n
# stations): the noise model then leaves something out, and the stations, not the model, set
# X's uncertainty. Below, the model stands (its own estimate is the less noisy one).
INFLATION_SIGNIFICANCE = 2.0


def covariance_inflation(model: Array, jackknife: Array | None, n_stations: int) -> float:
    """The factor the model covariance of X is widened by: the mean over the six axes of the
    jackknife's variance over the model's, where that is significantly above 1; else 1."""
    if jackknife is None or n_stations < 4:
        return 1.0
    ratio = float(np.mean(np.diag(jackknife) / np.diag(model)))
    threshold = 1.0 + INFLATION_SIGNIFICANCE * np.sqrt(2.0 / (n_stations - 1))
    return ratio if np.isfinite(ratio) and ratio > threshold else 1.0


def predict_corners_px(station: CornerStation, X: Array, T_base_board: Array,
                       camera: CameraModel) -> Array:
    """(M, 2) corners of a station predicted from its readings alone, pixels."""
    from mmv.calibration.camera import project_from

    T_cam_board = invert(X) @ invert(station.T_base_end) @ T_base_board
    return project_from(T_cam_board, station.p_board_mm, camera)

