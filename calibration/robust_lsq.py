"""Robust nonlinear least squares: Levenberg-Marquardt on the Huber cost, in numpy.

The joint refinement minimises ``1/2 sum rho(r_i^2)`` over a few dozen to a few hundred
unknowns, ``rho`` Huber with a threshold per residual (:func:`mmv.calibration.map_problem.
huber_loss`). scipy's ``least_squares`` does this, but importing ``scipy.optimize`` costs
0.3-0.6 s, most of what ``mmv calibrate`` spends beyond its corner detection on a pan/tilt
session; this is the same minimum with numpy alone.

Each step solves the damped Gauss-Newton system in variables scaled by the Jacobian's column
norms (scipy's ``x_scale="jac"``), so that the damped normal matrix has a unit diagonal plus
the damping. Its right-hand side is always the exact gradient of the Huber cost, ``J^T W r``
with the Huber weights ``w_i = min(1, c_i / |r_i|)``, so the minimum is where that vanishes,
whatever the matrix. The matrix is the cost's curvature in one of two forms:

- the reweighted one, ``J^T W J``: it trusts a residual beyond its threshold as much as
  its weight says, which keeps the steps short while the set of such residuals is still
  changing (far from the minimum);
- the Huber cost's own Gauss-Newton curvature, ``J^T D J`` with ``d_i`` 1 inside the
  threshold and 0 beyond (where the cost is linear in the residual): once that set is the
  same at two points in a row, the cost is locally a plain sum of squares and these steps
  converge as Gauss-Newton does, in two or three, where the reweighted ones gain a constant
  factor each (measured on the pan/tilt sessions: 10 evaluations instead of 29).

A step that lowers the cost is taken and the damping relaxed; one that does not is refused
and, unless the curvature was the Huber one (then the reweighted form is tried first), the
damping raised. The solve stops when the undamped step would lower the model's cost by less
than ``tolerance`` of the cost (its Newton decrement); that last step, when it is small, is
taken unevaluated.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# The damping starts at this fraction of the scaled normal matrix's unit diagonal: small, as
# the refinement starts from a linear solution near the minimum; a step that does not lower
# the cost raises it fourfold.
INITIAL_DAMPING = 1e-6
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

    Stops when the undamped Gauss-Newton step would lower the cost by less than
    ``tolerance`` of it and is small (taking it unevaluated), or a taken step lowers the
    cost by less than ``tolerance`` of it or moves the scaled unknowns by less than
    ``tolerance`` of their size, or after ``max_evaluations`` evaluations of ``fun``
    (returning the best point met).
    """
    z = np.asarray(z0, float).copy()
    r, J = fun(z)
    cost = huber_cost(r, thresholds)
    damping = INITIAL_DAMPING
    beyond = np.abs(r) > thresholds
    huber_curvature = False  # the set beyond the thresholds has not yet held still
    normal = _scaled_normal(r, J, thresholds, huber_curvature)
    evaluations = 1
    while evaluations < max_evaluations:
        N, g, scale = normal
        newton = _solve_or_none(N, g)
        decrement = -0.5 * float(g @ newton) if newton is not None else np.inf
        if newton is not None and 0.0 <= decrement <= tolerance * max(cost, 1e-300):
            # Converged. The last step is taken where it is small, as it is unless it runs
            # along a direction the data barely fix (there a tiny decrease allows a long
            # step): then a damped step, evaluated, moves the rest and leaves that direction,
            # and the solve stops on its small decrease.
            size = np.sqrt(tolerance) * (np.linalg.norm(z * scale) + 1.0)
            if np.linalg.norm(newton) <= size:
                return z + newton / scale
        damped = N.copy()
        damped[np.diag_indices_from(damped)] += damping
        step_s = _solve_or_none(damped, g)
        cost_new = np.inf
        if step_s is not None:
            z_new = z + step_s / scale
            r_new, J_new = fun(z_new)
            evaluations += 1
            if np.all(np.isfinite(r_new)):
                cost_new = huber_cost(r_new, thresholds)
        if step_s is not None and cost_new <= cost:
            small_cost = cost - cost_new <= tolerance * max(cost, 1e-300)
            small_step = np.linalg.norm(step_s) <= tolerance * (np.linalg.norm(z * scale)
                                                                + tolerance)
            z, r, J, cost = z_new, r_new, J_new, cost_new
            damping = max(damping / 3.0, MIN_DAMPING)
            if small_cost or small_step:
                break
            now_beyond = np.abs(r) > thresholds
            # With none beyond, the two curvatures are one matrix: a refused step would only
            # be tried again.
            huber_curvature = bool(now_beyond.any() and np.array_equal(now_beyond, beyond))
            beyond = now_beyond
            normal = _scaled_normal(r, J, thresholds, huber_curvature)
        elif huber_curvature:
            # No step, or a worse point, by the Huber curvature: the reweighted one next, at
            # the same damping.
            huber_curvature = False
            normal = _scaled_normal(r, J, thresholds, huber_curvature)
        else:
            damping *= 4.0
            if damping > MAX_DAMPING:
                break
    return z


def _solve_or_none(N: Array, g: Array) -> Array | None:
    """The step ``-N^-1 g``, or None where ``N`` is singular or the step not finite."""
    try:
        step = np.asarray(np.linalg.solve(N, -g), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    return step if np.all(np.isfinite(step)) else None


def _scaled_normal(r: Array, J: Array, thresholds: Array,
                   huber_curvature: bool = False) -> tuple[Array, Array, Array]:
    """The Gauss-Newton system at a point, in variables scaled by the column norms of the
    curvature's Jacobian: the normal matrix (unit diagonal), the gradient, the scales.

    The gradient is the Huber cost's, ``J^T W r``; the matrix is ``J^T W J`` (the
    reweighted curvature) or, with ``huber_curvature``, ``J^T D J`` with ``d_i = 1`` inside
    the threshold and 0 beyond. One product gives both the column norms (its diagonal) and
    the scaled matrix, without forming the scaled Jacobian; it is the same for every damping
    tried there.
    """
    w = huber_weights(r, thresholds)
    d = (np.abs(r) <= thresholds).astype(float) if huber_curvature else w
    Jd = J * np.sqrt(d)[:, None]
    M = Jd.T @ Jd
    scale = np.sqrt(np.diag(M))
    scale[scale == 0] = 1.0
    return M / np.outer(scale, scale), (J.T @ (w * r)) / scale, scale
