"""Noise levels of the joint refinement by restricted maximum likelihood.

The refinement weighs two kinds of measurement: the corners (noise ``sigma_px``) and, for
``end_pose`` stations, the robot's pose readings (rotation ``sigma_rot`` rad and translation
``sigma_t`` mm per axis). Users seldom know the robot's figures, so they are unknowns, with
the corner noise. This module estimates the three levels from a linearisation of the MAP
problem about its solution, ``e(dz) = e0 + A dz`` (raw units: pixels, radians, millimetres),
by maximising the restricted (REML) log-likelihood

    l(phi) = -1/2 [ min_dz |W (e0 + A dz)|^2 + log det Sigma + log det (A^T W^T W A) ],

``phi = log(sigma)``, ``W`` the whitening of the rows at ``phi`` (``W^T W = inv(Sigma)``),
plus a weak inverse-gamma hyperprior worth ``prior_rows`` rows at the user's robot figures,
by L-BFGS-B on its exact gradient (:func:`restricted_log_likelihood_gradient`).
Where the refinement models a pose-correlated error field (:mod:`mmv.calibration.map_problem`),
its two levels (rotation, translation per entry) are two more components, estimated the same
way; the field's unknowns are shared ones, and each station's prior rows meet them.

Why the likelihood and not Helmert's fixed-point re-estimates alone: on a few stations the
likelihood is flat along a ridge (more rotation noise or more translation noise explain the
same residuals), and the fixed-point iteration then crawls and stops where it started (on
the real eight-station set it ended at 0.024 deg from a start of 0.05 deg and at 0.10 deg
from 0.2 deg). The maximum does not depend on the start, and the curvature at it says how
well the data fix the levels: :func:`level_uncertainty` carries that into X's covariance,
``G Cov(phi) G^T`` with ``G = dX/dphi``, so a weakly determined split widens X honestly.

The rows' robust (Huber) weights are held at the solution; the levels only rescale rows.
:func:`fold_steps` re-estimates the levels without each station in turn, for the stations'
jackknife of X: on few stations the levels, and with them X, move when one station goes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# The search stays within this factor of the start on either side (log-space bounds): far
# enough for a figure that is 100x off, near enough that a flat likelihood cannot run away.
SEARCH_FACTOR = 1e3
# Relative step of the finite differences in log sigma for the curvature and dX/dphi.
DIFF_STEP = 0.02
# A fold's levels are searched to this relative tolerance on its log-likelihood (about 1e-3
# on each level): X's jackknife needs their move, not their last digit.
FOLD_FTOL = 1e-10


@dataclass(frozen=True)
class LinearisedRows:
    """The MAP problem linearised about its solution, as per-station blocks.

    The refinement's normal matrix is an arrow: the shared unknowns (X, then the board) meet
    every station, a station's own pose unknowns meet only the shared ones and themselves. So
    it is kept as blocks, each station's corner rows already reduced to them (robust weights
    included, for a corner noise of 1 px), and solved by eliminating the stations: a
    likelihood evaluation costs O(stations), and leaving a station out is dropping its blocks.
    Joint-angle stations' two unknowns are padded to six with inert ones.

    Attributes
    ----------
    Nxx, Nxs, Nss : (S, m, m), (S, m, 6), (S, 6, 6) each station's corner rows'
        contribution to the normal matrix: shared-shared, shared-own, own-own.
    gx, gs, cc : (S, m), (S, 6), (S,) the same for ``A^T e0`` and ``e0^T e0``.
    n_corners : (S,) corner rows per station.
    prior_e : (S, 6) raw prior residual (unknown minus reading); prior_w its robust weights.
    maps : (S, 6, 6) for robot stations the map M of the reading's noise (rotation,
        translation) onto the unknowns', ``Cov = M diag(s^2) M^T`` (the identity, or the
        first-order inversion of an eye-to-hand reading).
    is_pose : (S,) robot stations; the others' prior sigmas are in ``fixed_sigma``.
    fixed_sigma : (S, 6) a joint-angle station's prior sigmas (1 for the padding).
    coupling : (S, 6, m) the map H of the shared unknowns onto each station's prior rows,
        whose linearised residual is ``prior_e + ds - H dx`` (zero without an error field).
    field_e : (n_f,) the error field's unknowns at the linearisation (shared unknowns
        ``field_start ...``), whose prior rows are ``f / tau``; tau is level 3 for the first
        nine (rotation), level 4 for the rest. Empty without a field.
    field_start : where the field's unknowns begin among the shared ones.
    """

    Nxx: Array
    Nxs: Array
    Nss: Array
    gx: Array
    gs: Array
    cc: Array
    n_corners: Array
    prior_e: Array
    prior_w: Array
    maps: Array
    is_pose: NDArray[np.bool_]
    fixed_sigma: Array
    coupling: Array
    field_e: Array
    field_start: int = 12

    @classmethod
    def from_jacobian(cls, corner_e: Array, corner_A: Array, corner_w: Array,
                      corner_station: Array, station_cols: Sequence[NDArray[np.intp]],
                      station_e: Sequence[Array], station_w: Sequence[Array],
                      station_map: Sequence[Array | None],
                      station_fixed_sigma: Sequence[Array | None],
                      station_field: Sequence[Array] | None = None,
                      field_e: Array | None = None, field_start: int = 12) -> LinearisedRows:
        """Blocks of a linearisation given by rows.

        ``corner_e, corner_A, corner_w`` are the (Nc,) raw corner residuals (px), their
        (Nc, P) Jacobian and robust weights; ``corner_station`` each row's station. Per
        station: the (k,) columns of its own unknowns (k = 6, or 2 for joint angles), its
        (k,) raw prior residual and weights, either the (6, 6) map of its reading's noise
        or, for joint angles, its (2,) fixed prior sigmas, and the (k, n_f) map of the error
        field's unknowns onto its prior rows. The shared unknowns are the columns no station
        owns, in order (X's six first); the field's ``n_f`` begin at ``field_start``.
        """
        S = len(station_cols)
        owned = np.concatenate(station_cols) if S else np.zeros(0, np.intp)
        shared = np.setdiff1d(np.arange(corner_A.shape[1]), owned)
        m = len(shared)
        out = {k: np.zeros(shape) for k, shape in (
            ("Nxx", (S, m, m)), ("Nxs", (S, m, 6)), ("Nss", (S, 6, 6)), ("gx", (S, m)),
            ("gs", (S, 6)), ("cc", (S,)), ("n_corners", (S,)), ("prior_e", (S, 6)),
            ("prior_w", (S, 6)), ("maps", (S, 6, 6)), ("fixed_sigma", (S, 6)))}
        out["prior_w"][:] = 1.0
        out["fixed_sigma"][:] = 1.0
        out["maps"][:] = np.eye(6)
        f = np.zeros(0) if field_e is None else np.asarray(field_e, float)
        coupling = np.zeros((S, 6, m))
        is_pose = np.zeros(S, bool)
        for i, cols in enumerate(station_cols):
            rows = corner_station == i
            k = len(cols)
            w = corner_w[rows]
            Ax, As = corner_A[np.ix_(rows, shared)], corner_A[np.ix_(rows, cols)]
            e = corner_e[rows]
            out["Nxx"][i] = (Ax * w[:, None]).T @ Ax
            out["Nxs"][i, :, :k] = (Ax * w[:, None]).T @ As
            out["Nss"][i, :k, :k] = (As * w[:, None]).T @ As
            out["gx"][i] = Ax.T @ (w * e)
            out["gs"][i, :k] = As.T @ (w * e)
            out["cc"][i] = e @ (w * e)
            out["n_corners"][i] = rows.sum()
            out["prior_e"][i, :k] = station_e[i]
            out["prior_w"][i, :k] = station_w[i]
            if station_map[i] is not None:
                is_pose[i] = True
                out["maps"][i] = station_map[i]
            else:
                out["fixed_sigma"][i, :k] = station_fixed_sigma[i]
            if f.size and station_field is not None:
                coupling[i, :k, field_start:field_start + f.size] = station_field[i]
        return cls(is_pose=is_pose, coupling=coupling, field_e=f, field_start=field_start,
                   **out)

    def without_station(self, i: int) -> LinearisedRows:
        """The same linearisation without station i: its corner and prior rows and its own
        unknowns (the field's stay)."""
        keep = np.arange(len(self.cc)) != i
        return LinearisedRows(**{f.name: getattr(self, f.name)[keep] for f in fields(self)
                                 if f.name not in _GLOBAL},
                              **{name: getattr(self, name) for name in _GLOBAL})


# The fields of LinearisedRows that belong to no station.
_GLOBAL = ("field_e", "field_start")


def _prior_blocks(rows: LinearisedRows, s_rot: float, s_t: float,
                  gradient: bool = False) -> tuple[Array, float, Array | None]:
    """(S, 6, 6) each station's whitened prior normal block ``P = W^T diag(w) W``, the log
    det of the prior rows' covariance and, with ``gradient``, (2, S, 6, 6) the blocks'
    derivatives with respect to log s_rot and log s_t (zero for joint-angle stations)."""
    S = len(rows.cc)
    Winv = np.zeros((S, 6, 6))
    logdet = 0.0
    pose = rows.is_pose
    dP = np.zeros((2, S, 6, 6)) if gradient else None
    if pose.any():
        M = rows.maps[pose]
        var = np.array([s_rot**2] * 3 + [s_t**2] * 3)
        cov = (M * var) @ np.swapaxes(M, 1, 2)
        L = np.linalg.cholesky(cov)
        Winv[pose] = np.linalg.inv(L)
        logdet += 2 * float(np.sum(np.log(np.diagonal(L, axis1=1, axis2=2))))
        if dP is not None:
            # The whitening is the inverse Cholesky factor W0 = inv(L). With dcov = 2 M E
            # diag(var) M^T (E the level's three axes), L moves by L Phi(W0 dcov W0^T), Phi
            # the lower triangle with half its diagonal (Murray, "Differentiation of the
            # Cholesky decomposition", 2016): W0 by -Phi W0, P by -W0^T (Phi^T w + w Phi) W0.
            W0 = Winv[pose]
            Q = W0 @ M
            level = np.repeat(np.eye(2), 3, axis=1) * var  # (2, 6)
            Phi = (2 * (Q * level[:, None, None, :]) @ np.swapaxes(Q, 1, 2)
                   * (np.tril(np.ones((6, 6))) - np.eye(6) / 2))  # (2, S_pose, 6, 6)
            wPhi = rows.prior_w[pose][:, :, None] * Phi
            dP[:, pose] = -np.swapaxes(W0, 1, 2) @ (np.swapaxes(wPhi, 2, 3) + wPhi) @ W0
    if (~pose).any():
        fixed = rows.fixed_sigma[~pose]
        Winv[~pose] = np.eye(6) / fixed[:, :, None]
        logdet += 2 * float(np.sum(np.log(fixed)))
    W = Winv * np.sqrt(rows.prior_w)[:, :, None]
    return np.swapaxes(W, 1, 2) @ W, logdet, dP


def restricted_log_likelihood(rows: LinearisedRows, sigmas: Array) -> tuple[float, Array]:
    """``l(phi)`` of the module docstring at ``sigmas`` (px, rad, mm, and with an error field
    its rotation and translation levels), and the step of the shared unknowns (X's first) to
    the weighted least-squares solution there.

    The stations are eliminated first (Schur complement): with ``D_s`` a station's own block
    and ``C_s`` its coupling to the shared unknowns, the shared system is ``Nxx - sum C_s
    D_s^-1 C_s^T``, and ``log det N = sum log det D_s + log det`` of that.
    """
    ll, dz_x, _ = _likelihood(rows, sigmas, gradient=False)
    return ll, dz_x


def restricted_log_likelihood_gradient(rows: LinearisedRows,
                                       sigmas: Array) -> tuple[float, Array]:
    """``l(phi)`` at ``sigmas`` as :func:`restricted_log_likelihood` gives it, and (L,) its
    exact gradient with respect to ``phi = log(sigmas)``.

    Each level k only scales its rows' weights (``exp(-2 phi_k)`` for the corners and the
    field's prior rows; through the covariance blocks ``M diag(s^2) M^T`` for a station's
    prior rows), so ``dl/dphi_k = -1/2 [d cost + d log det Sigma + trace(N^-1 dN)]``, with
    ``d cost`` the weighted residual sum of squares' derivative at the fixed solution (the
    minimum's envelope), ``d log det Sigma`` twice the level's number of rows, and the trace
    taken over the blocks of ``N^-1`` the arrow gives: ``S^-1``, ``-S^-1 C_s D_s^-1`` and
    ``D_s^-1 + D_s^-1 C_s^T S^-1 C_s D_s^-1`` (S the shared system).
    """
    ll, _, grad = _likelihood(rows, sigmas, gradient=True)
    assert grad is not None  # asked for
    return ll, grad


def _likelihood(rows: LinearisedRows, sigmas: Array,
                gradient: bool) -> tuple[float, Array, Array | None]:
    """``l``, the shared unknowns' step and, with ``gradient``, (L,) ``dl/dphi``."""
    s_px, s_rot, s_t = sigmas[:3]
    k = 1.0 / s_px**2
    P, logdet_prior, dP = _prior_blocks(rows, s_rot, s_t, gradient)
    # The prior rows are prior_e + ds - H dx: H^T P H, -H^T P and -H^T P e join the shared
    # unknowns' blocks.
    HP = np.einsum("sim,sij->smj", rows.coupling, P)  # (S, m, 6)
    D = rows.Nss * k + P
    C = rows.Nxs * k - HP
    g_s = rows.gs * k + np.einsum("sij,sj->si", P, rows.prior_e)
    c = float(np.sum(rows.cc) * k + np.einsum("si,sij,sj->", rows.prior_e, P, rows.prior_e))
    L = np.linalg.cholesky(D)
    logdet_N = 2 * float(np.sum(np.log(np.diagonal(L, axis1=1, axis2=2))))
    # One LU of each D for all its solves (and, for the gradient, D^-1 itself); L gives the
    # log det and the check that D is positive definite. Solving with L would need a batched
    # triangular solve, which numpy lacks; inverting D (or L) and multiplying made l's
    # round-off fifty times the solve's (5e-11 against 1e-12 on a value of 2000; cond D
    # reaches 1e8 on an arm session).
    m = C.shape[1]
    rhs = [np.swapaxes(C, 1, 2), g_s[:, :, None]]
    if gradient:
        rhs.append(np.broadcast_to(np.eye(6), D.shape))
    solved = np.linalg.solve(D, np.concatenate(rhs, axis=2))
    Dinv_Ct, Dinv_g = solved[:, :, :m], solved[:, :, m]  # (S, 6, m), (S, 6)
    corner_Nxx, corner_gx = np.sum(rows.Nxx, axis=0), np.sum(rows.gx, axis=0)
    Nxx = corner_Nxx * k + np.einsum("smj,sjn->mn", HP, rows.coupling)
    g_x = corner_gx * k - np.einsum("smj,sj->m", HP, rows.prior_e)
    n_f = rows.field_e.size
    tau = np.where(np.arange(n_f) < 9, sigmas[3], sigmas[4]) if n_f else np.zeros(0)
    idx = rows.field_start + np.arange(n_f)
    if n_f:
        Nxx[idx, idx] += 1.0 / tau**2
        g_x[idx] += rows.field_e / tau**2
        c += float(np.sum((rows.field_e / tau) ** 2))
        logdet_prior += 2 * float(np.sum(np.log(tau)))
    schur = Nxx - np.einsum("sij,sjk->ik", C, Dinv_Ct)
    Lx = np.linalg.cholesky(schur)
    logdet_N += 2 * float(np.sum(np.log(np.diag(Lx))))
    dz_x = -np.linalg.solve(schur, g_x - np.einsum("sij,sj->i", C, Dinv_g))
    # The stations' steps are -D^-1 (g_s + C^T dz_x); the minimum is c + g^T dz.
    dz_s = -Dinv_g - np.einsum("sij,j->si", Dinv_Ct, dz_x)
    cost = c + float(g_x @ dz_x) + float(np.einsum("si,si->", g_s, dz_s))
    logdet_sigma = 2 * float(np.sum(rows.n_corners)) * np.log(s_px) + logdet_prior
    ll = -0.5 * (cost + logdet_sigma + logdet_N)
    if dP is None:
        return ll, dz_x, None
    # The blocks of N^-1 that meet a station: (x, x), (x, s) and (s, s).
    Sinv = np.linalg.inv(schur)
    inv_xs = -Sinv @ np.swapaxes(Dinv_Ct, 1, 2)  # (S, m, 6)
    inv_ss = solved[:, :, m + 1:] + Dinv_Ct @ Sinv @ np.swapaxes(Dinv_Ct, 1, 2)  # (S, 6, 6)
    # d = d(cost + log det Sigma + log det N) / d phi, level by level.
    d = np.zeros(len(sigmas))
    # Corners: k scales their rows, dk/dphi = -2k; their residual sum of squares at dz (for
    # a noise of 1 px) and trace(N^-1 N_corners).
    Nxs_ds = np.sum(rows.Nxs @ dz_s[:, :, None], axis=0)[:, 0]
    rss = (float(np.sum(rows.cc)) + 2 * float(corner_gx @ dz_x) + 2 * float(np.sum(rows.gs * dz_s))
           + float(dz_x @ (corner_Nxx @ dz_x + 2 * Nxs_ds))
           + float(np.sum(dz_s * (rows.Nss @ dz_s[:, :, None])[:, :, 0])))
    trace = (float(np.sum(Sinv * corner_Nxx)) + 2 * float(np.sum(inv_xs * rows.Nxs))
             + float(np.sum(inv_ss * rows.Nss)))
    d[0] = 2 * float(np.sum(rows.n_corners)) - 2 * k * (rss + trace)
    # Robot levels: a station's prior rows enter N as V^T P V, V = [-H, I] on (dx, ds), so
    # their share is trace(dP (r r^T + V N^-1 V^T)), r the prior residual at dz.
    H = rows.coupling
    r = rows.prior_e + dz_s - np.einsum("sim,m->si", H, dz_x)
    H_inv_xs = H @ inv_xs
    Z = (H @ Sinv @ np.swapaxes(H, 1, 2) - H_inv_xs - np.swapaxes(H_inv_xs, 1, 2) + inv_ss
         + r[:, :, None] * r[:, None, :])
    d[1:3] = np.einsum("jsab,sba->j", dP, Z) + 6 * float(np.sum(rows.is_pose))
    if n_f:
        # The field's rows (f + df) / tau, a diagonal prior on its shared unknowns.
        share = 2 - 2 / tau**2 * ((rows.field_e + dz_x[idx]) ** 2 + Sinv[idx, idx])
        d[3], d[4] = np.sum(share[:9]), np.sum(share[9:])
    return ll, dz_x, -0.5 * d


def _log_hyperprior(phi: Array, start: Array, prior_rows: float) -> float:
    """Inverse-gamma on each robot variance, worth ``prior_rows`` rows at the user's figure,
    in log sigma: ``-n0 phi - n0 s0^2 exp(-2 phi) / 2``; flat for the corner noise."""
    return float(sum(-prior_rows * p - prior_rows * s0**2 * np.exp(-2 * p) / 2
                     for p, s0 in zip(phi[1:], start[1:])))


def _log_hyperprior_gradient(phi: Array, start: Array, prior_rows: float) -> Array:
    """(L,) the derivative of :func:`_log_hyperprior` with respect to phi."""
    out = -prior_rows + prior_rows * start**2 * np.exp(-2 * phi)
    out[0] = 0.0
    return out


@dataclass(frozen=True)
class Levels:
    """The estimated levels (px, rad, mm, and an error field's rad and mm) and, where
    determined, their uncertainty.

    phi_covariance : (L, L) covariance of ``log sigma`` from the curvature of the
        log-posterior at its maximum (rows and columns of a fixed level are zero); None when
        the curvature is not negative definite.
    dX_dphi : (6, L) derivative of X's unknowns (omega rad, t mm) with respect to phi.
    figures, free : the starting figures and which levels were estimated, to estimate them
        again on part of the data (:func:`fold_steps`).
    """

    sigmas: Array
    phi_covariance: Array | None = None
    dX_dphi: Array | None = None
    figures: Array | None = None
    free: tuple[bool, ...] = ()

    def x_covariance(self) -> Array:
        """(6, 6) X's covariance from the levels' uncertainty: ``G Cov(phi) G^T``."""
        if self.phi_covariance is None or self.dX_dphi is None:
            return np.zeros((6, 6))
        G = self.dX_dphi
        return G @ self.phi_covariance @ G.T


def estimate_levels(rows: LinearisedRows, current: Array, figures: Array,
                    free: Sequence[bool], floor_px: float, prior_rows: float,
                    ftol: float = 1e-14) -> Array:
    """The REML levels (px, rad, mm; an error field's after) of ``rows``, searched from
    ``current`` (which also holds the fixed ones, ``free`` False); ``figures`` are the starting
    figures (the hyperprior's centres, and the search stays within SEARCH_FACTOR of them);
    ``ftol`` the search's relative tolerance on the log-likelihood."""
    # Only end-pose stations estimate levels: a pan/tilt calibration does without the import.
    from scipy.optimize import minimize

    current = np.asarray(current, float)
    figures = np.asarray(figures, float)
    free_idx = np.flatnonzero(free)
    if free_idx.size == 0:
        return current
    phi0 = np.log(current)

    def negative(u: Array) -> tuple[float, Array]:
        phi = phi0.copy()
        phi[free_idx] = u
        try:
            ll, grad = restricted_log_likelihood_gradient(rows, np.exp(phi))
        except np.linalg.LinAlgError:
            return 1e300, np.zeros(u.size)
        grad += _log_hyperprior_gradient(phi, figures, prior_rows)
        return -(ll + _log_hyperprior(phi, figures, prior_rows)), -grad[free_idx]

    span = np.log(SEARCH_FACTOR)
    centre = np.log(figures)
    bounds = [(max(centre[i] - span, np.log(floor_px)) if i == 0 else centre[i] - span,
               centre[i] + span) for i in free_idx]
    u0 = np.clip(phi0[free_idx], [b[0] for b in bounds], [b[1] for b in bounds])
    options = {"ftol": ftol, "gtol": 1e-9, "maxiter": 200}
    res = minimize(negative, u0, jac=True, method="L-BFGS-B", bounds=bounds, options=options)
    if res.nit <= 1:
        # Stopped at its start. L-BFGS-B's first step is the gradient itself, hundreds per
        # unit of log sigma for a few thousand rows: it can reach a corner of the bounds where
        # the likelihood is 1e9 or not defined, and the line search fails there (whether it
        # does depends on round-off: on one BLAS thread and not on two). The search per row
        # takes about a Newton step for the corner noise instead; the higher posterior wins
        # (per row, noise-free corners at their floor were seen to stop short in turn).
        # n_corners counts corner rows; a joint-angle station has two prior rows.
        n_rows = float(np.sum(rows.n_corners) + np.sum(np.where(rows.is_pose, 6, 2))
                       + rows.field_e.size)

        def per_row(u: Array) -> tuple[float, Array]:
            f, grad = negative(u)
            return f / n_rows, grad / n_rows

        retry = minimize(per_row, u0, jac=True, method="L-BFGS-B", bounds=bounds,
                         options=dict(options, gtol=1e-9 / n_rows))
        if negative(retry.x)[0] < res.fun:
            res = retry
    # The fixed levels come back as given, not through exp(log(x)), one rounding off.
    levels = current.copy()
    levels[free_idx] = np.exp(res.x)
    return levels


def level_uncertainty(rows: LinearisedRows, sigmas: Array, figures: Array,
                      free: Sequence[bool], prior_rows: float) -> Levels:
    """The curvature of the log-posterior at ``sigmas`` (central differences in log sigma)
    and X's derivative with respect to the levels there."""
    free_idx = np.flatnonzero(free)
    phi = np.log(np.asarray(sigmas, float))
    figures = np.asarray(figures, float)
    if free_idx.size == 0:
        return Levels(np.asarray(sigmas, float), figures=figures, free=tuple(free))

    def f(p: Array) -> tuple[float, Array]:
        ll, dz = restricted_log_likelihood(rows, np.exp(p))
        return ll + _log_hyperprior(p, figures, prior_rows), dz[:6]

    try:
        return _curvature(f, phi, free_idx, np.asarray(sigmas, float), figures, tuple(free))
    except np.linalg.LinAlgError:
        # Levels at a bound (noise-free data: the corner noise at its floor) can make the
        # normal matrix numerically singular: the levels' uncertainty is then not known.
        return Levels(np.asarray(sigmas, float), figures=figures, free=tuple(free))


def _curvature(f, phi: Array, free_idx: NDArray[np.intp], sigmas: Array, figures: Array,
               free: tuple[bool, ...]) -> Levels:
    h = DIFF_STEP
    f0, x0 = f(phi)
    k = free_idx.size
    n = phi.size
    H = np.zeros((k, k))
    G = np.zeros((6, n))
    plus, minus = [], []
    for a, i in enumerate(free_idx):
        e = np.zeros(n)
        e[i] = h
        fp, xp = f(phi + e)
        fm, xm = f(phi - e)
        plus.append(fp)
        minus.append(fm)
        H[a, a] = (fp - 2 * f0 + fm) / h**2
        G[:, i] = (xp - xm) / (2 * h)
    for a, i in enumerate(free_idx):
        for b in range(a + 1, k):
            j = free_idx[b]
            e = np.zeros(n)
            e[i] = e[j] = h
            fpp = f(phi + e)[0]
            fmm = f(phi - e)[0]
            # f(+,+) + f(-,-) - f(+,0) - f(-,0) - f(0,+) - f(0,-) + 2 f0 = 2 h^2 H_ij
            H[a, b] = H[b, a] = (fpp + fmm - plus[a] - minus[a] - plus[b] - minus[b]
                                 + 2 * f0) / (2 * h**2)
    cov = None
    try:
        C = np.linalg.inv(-H)
        if np.all(np.linalg.eigvalsh((C + C.T) / 2) > 0):
            cov = np.zeros((n, n))
            cov[np.ix_(free_idx, free_idx)] = (C + C.T) / 2
    except np.linalg.LinAlgError:
        cov = None
    return Levels(sigmas, cov, G, figures, free)


def fold_steps(rows: LinearisedRows, sigmas: Array, figures: Array, free: Sequence[bool],
               floor_px: float, prior_rows: float) -> Array:
    """(n, 6) X's move without each station, its noise levels re-estimated without it.

    Each fold is the linearisation without station i (:meth:`LinearisedRows.without_station`),
    its levels maximised again from ``sigmas``, and X's part of the weighted least-squares
    step at those levels: one Gauss-Newton step of the leave-one-station-out solve.
    """
    out = []
    for i in range(len(rows.cc)):
        fold = rows.without_station(i)
        lv = estimate_levels(fold, sigmas, figures, free, floor_px, prior_rows, FOLD_FTOL)
        out.append(restricted_log_likelihood(fold, lv)[1][:6])
    return np.array(out)
