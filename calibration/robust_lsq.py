"""Robust nonlinear least squares: Levenberg-Marquardt on the Huber cost, in numpy.

The joint refinement minimises ``1/2 sum rho(r_i^2)`` over a few dozen to a few hundred
unknowns, ``rho`` Huber with a threshold per residual (:func:`mmv.calibration.map_problem.
huber_loss`). scipy's ``least_squares`` does this, but importing ``scipy.optimize`` costs
0.3-0.6 s, most of what ``mmv calibrate`` spends beyond its corner detection on a pan/tilt
session; this is the same minimum with numpy alone.

Each step reweights (the Huber weights ``w_i = min(1, c_i / |r_i|)``, whose fixed point is
the Huber cost's stationary point: its gradient is ``J^T W r``) and solves the damped
Gauss-Newton system in variables scaled by the Jacobian's column norms (scipy's
``x_scale="jac"``), so that the damped normal matrix has a unit diagonal plus the damping: its
conditioning only slows the steps, the minimum is where the exact gradient vanishes. A step
that lowers the cost is taken and the damping relaxed; one that does not is refused and the
damping raised.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# The damping starts at this fraction of the scaled normal matrix's unit diagonal.
INITIAL_DAMPING = 1e-3
# Damping bounds: below, a step is plain Gauss-Newton; above, no step lowers the cost.
MIN_DAMPING, MAX_DAMPING = 1e-12, 1e12


def huber_weights(r: Array, thresholds: Array) -> Array:
    """The reweighting of each residual, ``min(1, c / |r|)``: 1 inside its threshold (which
    may be far larger than any residual without overflow)."""
    a = np.abs(r)
    beyond = a > thresholds
    return np.where(beyond, thresholds / np.where(beyond, a, 1.0), 1.0)


def huber_cost(r: Array, thresholds: Array) -> float:
    """``1/2 sum rho(r^2)``: ``r^2`` inside the threshold, ``2 c |r| - c^2`` beyond."""
    a = np.abs(r)
    inside = a <= thresholds
    return 0.5 * float(np.sum(np.where(inside, r**2, 2 * thresholds * a - thresholds**2)))


def robust_least_squares(fun: Callable[[Array], tuple[Array, Array]], z0: Array,
                         thresholds: Array, tolerance: float = 1e-13,
                         max_evaluations: int = 200) -> Array:
    """The minimum of the Huber cost of ``fun(z) = (r, J)`` from ``z0``.

    Stops when a taken step lowers the cost by less than ``tolerance`` of it, or moves the
    scaled unknowns by less than ``tolerance`` of their size, or after ``max_evaluations``
    evaluations of ``fun`` (returning the best point met).
    """
    z = np.asarray(z0, float).copy()
    r, J = fun(z)
    cost = huber_cost(r, thresholds)
    damping = INITIAL_DAMPING
    normal = _scaled_normal(r, J, thresholds)
    for _ in range(max_evaluations - 1):
        N, g, scale = normal
        N = N.copy()
        N[np.diag_indices_from(N)] += damping
        try:
            step_s = np.linalg.solve(N, -g)
        except np.linalg.LinAlgError:
            damping *= 4.0
            if damping > MAX_DAMPING:
                break
            continue
        step = step_s / scale
        z_new = z + step
        r_new, J_new = fun(z_new)
        cost_new = huber_cost(r_new, thresholds) if np.all(np.isfinite(r_new)) else np.inf
        if cost_new <= cost:
            small_cost = cost - cost_new <= tolerance * max(cost, 1e-300)
            small_step = np.linalg.norm(step_s) <= tolerance * (np.linalg.norm(z * scale)
                                                                + tolerance)
            z, r, J, cost = z_new, r_new, J_new, cost_new
            damping = max(damping / 3.0, MIN_DAMPING)
            if small_cost or small_step:
                break
            normal = _scaled_normal(r, J, thresholds)
        else:
            damping *= 4.0
            if damping > MAX_DAMPING:
                break
    return z


def _scaled_normal(r: Array, J: Array, thresholds: Array) -> tuple[Array, Array, Array]:
    """The reweighted Gauss-Newton system at a point, in variables scaled by the weighted
    Jacobian's column norms: the normal matrix (unit diagonal), the gradient, the scales.

    One product ``Jw^T Jw`` gives both the column norms (its diagonal) and the scaled matrix,
    without forming the scaled Jacobian; it is the same for every damping tried there.
    """
    w = np.sqrt(huber_weights(r, thresholds))
    Jw = J * w[:, None]
    M = Jw.T @ Jw
    scale = np.sqrt(np.diag(M))
    scale[scale == 0] = 1.0
    return M / np.outer(scale, scale), (Jw.T @ (w * r)) / scale, scale
