"""Noise levels of the joint refinement by restricted maximum likelihood (issue 10).

The refinement weighs two kinds of measurement: the corners (noise ``sigma_px``) and, for
``end_pose`` stations, the robot's pose readings (rotation ``sigma_rot`` rad and translation
``sigma_t`` mm per axis). Users seldom know the robot's figures, so they are unknowns, with
the corner noise. This module estimates the three levels from a linearisation of the MAP
problem about its solution, ``e(dz) = e0 + A dz`` (raw units: pixels, radians, millimetres),
by maximising the restricted (REML) log-likelihood

    l(phi) = -1/2 [ min_dz |W (e0 + A dz)|^2 + log det Sigma + log det (A^T W^T W A) ],

``phi = log(sigma)``, ``W`` the whitening of the rows at ``phi`` (``W^T W = inv(Sigma)``),
plus a weak inverse-gamma hyperprior worth ``prior_rows`` rows at the user's robot figures.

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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

Array = NDArray[np.float64]

# The search stays within this factor of the start on either side (log-space bounds): far
# enough for a figure that is 100x off, near enough that a flat likelihood cannot run away.
SEARCH_FACTOR = 1e3
# Relative step of the finite differences in log sigma for the curvature and dX/dphi.
DIFF_STEP = 0.02


@dataclass(frozen=True)
class LinearisedRows:
    """The MAP problem linearised about its solution, by kind of row.

    Attributes
    ----------
    corner_e, corner_A : (Nc,) raw corner residuals (px) and (Nc, P) their Jacobian.
    corner_w : (Nc,) robust weights of the corner rows at the solution (1 inside Huber).
    corner_station : (Nc,) the station index of each corner row.
    station_cols : per station, the (k,) columns of its own pose unknowns (k = 6 or 2).
    station_e : per station, (k,) raw prior residual: unknown minus reading.
    station_w : per station, (k,) robust weights of its (whitened) prior rows.
    station_map : per pose station (k = 6), the (6, 6) map M of the robot's reading noise
        (rotation, translation) onto the unknowns' residual, ``Cov = M diag(s^2) M^T`` (the
        identity, or the first-order inversion of an eye-to-hand reading); None for a
        joint-angle station, whose (2,) prior sigmas are then in ``station_fixed_sigma``.
    """

    corner_e: Array
    corner_A: Array
    corner_w: Array
    corner_station: Array
    station_cols: Sequence[Array]
    station_e: Sequence[Array]
    station_w: Sequence[Array]
    station_map: Sequence[Array | None]
    station_fixed_sigma: Sequence[Array | None]
    n_params: int

    def __post_init__(self) -> None:
        w = self.corner_w
        # The corner part of the normal equations does not depend on the levels but for a
        # factor 1 / sigma_px^2: formed once.
        object.__setattr__(self, "_Nc", (self.corner_A * w[:, None]).T @ self.corner_A)
        object.__setattr__(self, "_gc", self.corner_A.T @ (w * self.corner_e))
        object.__setattr__(self, "_cc", float(self.corner_e @ (w * self.corner_e)))

    def without_station(self, i: int) -> LinearisedRows:
        """The same linearisation without station i: its corner and prior rows and its own
        unknowns (X's and the board's stay the first twelve)."""
        keep = np.ones(self.n_params, bool)
        keep[self.station_cols[i]] = False
        index = np.cumsum(keep) - 1
        rows = self.corner_station != i
        others = [j for j in range(len(self.station_cols)) if j != i]
        return LinearisedRows(self.corner_e[rows], self.corner_A[np.ix_(rows, keep)],
                              self.corner_w[rows], self.corner_station[rows],
                              [index[self.station_cols[j]] for j in others],
                              [self.station_e[j] for j in others],
                              [self.station_w[j] for j in others],
                              [self.station_map[j] for j in others],
                              [self.station_fixed_sigma[j] for j in others],
                              int(keep.sum()))


def _station_whitening(M: Array | None, fixed: Array | None, s_rot: float,
                       s_t: float) -> tuple[Array, float]:
    """(k, k) whitening of one station's prior rows and the log det of their covariance."""
    if M is None:
        return np.diag(1.0 / fixed), float(2 * np.sum(np.log(fixed)))
    cov = (M * np.array([s_rot**2] * 3 + [s_t**2] * 3)) @ M.T
    L = np.linalg.cholesky(cov)
    return np.linalg.inv(L), float(2 * np.sum(np.log(np.diag(L))))


def _normal_system(rows: LinearisedRows, sigmas: Array) -> tuple[Array, Array, float, float]:
    """N = A^T W^T W A, g = A^T W^T W e0, c = |W e0|^2 and log det Sigma at ``sigmas``."""
    s_px, s_rot, s_t = sigmas
    N = rows._Nc / s_px**2
    g = rows._gc / s_px**2
    c = rows._cc / s_px**2
    logdet = 2 * len(rows.corner_e) * np.log(s_px)
    for cols, e, w, M, fixed in zip(rows.station_cols, rows.station_e, rows.station_w,
                                    rows.station_map, rows.station_fixed_sigma):
        Wi, ld = _station_whitening(M, fixed, s_rot, s_t)
        Wi = Wi * np.sqrt(w)[:, None]
        Ni = Wi.T @ Wi
        N[np.ix_(cols, cols)] += Ni
        g[cols] += Ni @ e
        c += float(e @ Ni @ e)
        logdet += ld
    return N, g, float(c), float(logdet)


def restricted_log_likelihood(rows: LinearisedRows, sigmas: Array) -> tuple[float, Array]:
    """``l(phi)`` of the module docstring at ``sigmas`` (px, rad, mm), and the step dz to
    the weighted least-squares solution there."""
    N, g, c, logdet = _normal_system(rows, sigmas)
    L = np.linalg.cholesky(N)
    dz = -np.linalg.solve(N, g)
    cost = c + float(g @ dz)
    return -0.5 * (cost + logdet + 2 * float(np.sum(np.log(np.diag(L))))), dz


def _log_hyperprior(phi: Array, start: Array, prior_rows: float) -> float:
    """Inverse-gamma on each robot variance, worth ``prior_rows`` rows at the user's figure,
    in log sigma: ``-n0 phi - n0 s0^2 exp(-2 phi) / 2``; flat for the corner noise."""
    return float(sum(-prior_rows * p - prior_rows * s0**2 * np.exp(-2 * p) / 2
                     for p, s0 in zip(phi[1:], start[1:])))


@dataclass(frozen=True)
class Levels:
    """The estimated levels (px, rad, mm) and, where determined, their uncertainty.

    phi_covariance : (3, 3) covariance of ``log sigma`` from the curvature of the
        log-posterior at its maximum (rows and columns of a fixed level are zero); None when
        the curvature is not negative definite.
    dX_dphi : (6, 3) derivative of X's unknowns (omega rad, t mm) with respect to phi.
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
                    free: Sequence[bool], floor_px: float, prior_rows: float) -> Array:
    """The REML levels (px, rad, mm) of ``rows``, searched from ``current`` (which also holds
    the fixed ones, ``free`` False); ``figures`` are the starting figures (the hyperprior's
    centres, and the search stays within SEARCH_FACTOR of them)."""
    current = np.asarray(current, float)
    figures = np.asarray(figures, float)
    free_idx = np.flatnonzero(free)
    if free_idx.size == 0:
        return current
    phi0 = np.log(current)

    def negative(u: Array) -> float:
        phi = phi0.copy()
        phi[free_idx] = u
        try:
            ll = restricted_log_likelihood(rows, np.exp(phi))[0]
        except np.linalg.LinAlgError:
            return 1e300
        return -(ll + _log_hyperprior(phi, figures, prior_rows))

    span = np.log(SEARCH_FACTOR)
    centre = np.log(figures)
    bounds = [(max(centre[i] - span, np.log(floor_px)) if i == 0 else centre[i] - span,
               centre[i] + span) for i in free_idx]
    u0 = np.clip(phi0[free_idx], [b[0] for b in bounds], [b[1] for b in bounds])
    res = minimize(negative, u0, method="L-BFGS-B", bounds=bounds,
                   options={"ftol": 1e-14, "gtol": 1e-9, "maxiter": 200})
    phi = phi0.copy()
    phi[free_idx] = res.x
    return np.exp(phi)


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


def _curvature(f, phi: Array, free_idx: Array, sigmas: Array, figures: Array,
               free: tuple[bool, ...]) -> Levels:
    h = DIFF_STEP
    f0, x0 = f(phi)
    k = free_idx.size
    H = np.zeros((k, k))
    G = np.zeros((6, 3))
    plus, minus = [], []
    for a, i in enumerate(free_idx):
        e = np.zeros(3)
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
            e = np.zeros(3)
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
            cov = np.zeros((3, 3))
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
    for i in range(len(rows.station_cols)):
        fold = rows.without_station(i)
        lv = estimate_levels(fold, sigmas, figures, free, floor_px, prior_rows)
        out.append(restricted_log_likelihood(fold, lv)[1][:6])
    return np.array(out)
