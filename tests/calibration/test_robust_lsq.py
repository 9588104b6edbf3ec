"""Levenberg-Marquardt on the Huber cost against scipy's least_squares, on the same problems."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from mmv.calibration.map_problem import huber_loss
from mmv.calibration.robust_lsq import (
    _scaled_normal,
    huber_cost,
    huber_weights,
    robust_least_squares,
)


def _curve(seed: int, outliers: int):
    """An exponential fit with a few gross outliers: r(z) = z0 exp(z1 t) + z2 - y."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2, 60)
    y = 2.0 * np.exp(-1.3 * t) + 0.5 + rng.normal(0, 0.01, t.size)
    y[rng.choice(t.size, outliers, replace=False)] += rng.normal(0, 1.0, outliers)

    def fun(z):
        e = np.exp(z[1] * t)
        return z[0] * e + z[2] - y, np.column_stack([e, z[0] * t * e, np.ones_like(t)])

    return fun, np.full(t.size, 0.03)


def _scipys(fun, z0, c, tolerance):
    """scipy's minimum of the same Huber cost, the reference. Its Jacobian is handed over as
    a copy: scipy 1.15 (the lock's on Python 3.10) scales it in place under a robust loss,
    and a test function that returns one array every time then drifts away from its data."""
    return least_squares(lambda z: fun(z)[0], z0, jac=lambda z: np.array(fun(z)[1]),
                         loss=huber_loss(c), x_scale="jac", ftol=tolerance, xtol=tolerance,
                         gtol=tolerance).x


@pytest.mark.parametrize("seed,outliers", [(0, 0), (1, 5), (2, 12)])
def test_the_minimum_is_scipys(seed, outliers):
    fun, c = _curve(seed, outliers)
    z0 = np.array([1.0, -0.5, 0.0])
    ours = robust_least_squares(fun, z0, c)
    theirs = _scipys(fun, z0, c, 1e-13)
    np.testing.assert_allclose(ours, theirs, atol=1e-8)
    # And it is a minimum of the Huber cost: the reweighted gradient vanishes there.
    r, J = fun(ours)
    w = np.minimum(1.0, c / np.abs(r))
    assert np.abs(J.T @ (w * r)).max() < 1e-7


def test_the_huber_cost_is_scipys_rho():
    r = np.array([-2.0, -0.1, 0.0, 0.05, 3.0])
    c = np.full(5, 0.5)
    assert huber_cost(r, c) == pytest.approx(0.5 * np.sum(huber_loss(c)(r**2)[0]))


def test_an_exact_model_is_fitted_exactly():
    fun, c = _curve(3, 0)

    def exact(z):
        r, J = fun(z)
        r0, _ = fun(np.array([2.0, -1.3, 0.5]))
        return r - r0, J

    z = robust_least_squares(exact, np.array([1.0, -0.5, 0.0]), c)
    np.testing.assert_allclose(z, [2.0, -1.3, 0.5], atol=1e-10)


def test_a_diverging_model_returns_the_best_point_met():
    """A cost that is NaN away from the start: the start is kept, no exception."""
    def fun(z):
        r = np.array([z[0] - 1.0, np.nan if z[0] != 0.0 else 0.0])
        return r, np.array([[1.0], [0.0]])

    z = robust_least_squares(fun, np.array([0.0]), np.array([1.0, 1.0]))
    assert z[0] == 0.0


def test_the_scaled_normal_system_is_the_scaled_jacobians():
    """One product gives the column norms and the scaled system: the same as scaling the
    weighted Jacobian by its column norms first."""
    fun, c = _curve(1, 5)
    r, J = fun(np.array([1.0, -0.5, 0.0]))
    N, g, scale = _scaled_normal(r, J, c)
    w = np.sqrt(huber_weights(r, c))
    Jw = J * w[:, None]
    Js = Jw / np.linalg.norm(Jw, axis=0)
    np.testing.assert_allclose(scale, np.linalg.norm(Jw, axis=0), rtol=1e-12)
    np.testing.assert_allclose(N, Js.T @ Js, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g, Js.T @ (w * r), rtol=1e-12, atol=1e-12 * np.abs(g).max())


def _counted(fun):
    calls = []

    def counted(z):
        calls.append(z)
        return fun(z)

    return counted, calls


def _line_with_outliers(seed: int, outliers: int):
    """A straight-line fit (linear in z) with gross outliers: its Huber cost is piecewise
    quadratic, so once the residuals beyond the threshold are known one step solves it."""
    rng = np.random.default_rng(seed)
    t = np.linspace(-1, 1, 80)
    y = 0.7 * t - 0.2 + rng.normal(0, 0.01, t.size)
    y[rng.choice(t.size, outliers, replace=False)] += rng.choice([-1, 1], outliers) * 0.5
    A = np.column_stack([t, np.ones_like(t)])
    return (lambda z: (A @ z - y, A)), np.full(t.size, 0.03)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_once_the_outliers_settle_it_converges_as_gauss_newton(seed):
    """Reweighting alone gains a constant factor a step on this problem (12 or more
    evaluations from the start below); with the Huber curvature once the set of residuals
    beyond the threshold holds still, a handful."""
    fun, c = _line_with_outliers(seed, 8)
    counted, calls = _counted(fun)
    z = robust_least_squares(counted, np.array([0.0, 0.0]), c)
    theirs = _scipys(fun, np.array([0.0, 0.0]), c, 1e-14)
    np.testing.assert_allclose(z, theirs, atol=1e-9)
    assert len(calls) <= 6


@pytest.mark.parametrize("seed", [3, 5, 8])
def test_a_far_start_with_many_outliers_still_reaches_scipys_minimum(seed):
    """A third of the points gross outliers and a start far off: the Huber curvature's steps
    are refused where its set of outliers is wrong, and the reweighted ones carry on."""
    fun, c = _curve(seed, 20)
    z0 = np.array([6.0, -4.0, 2.0])
    ours = robust_least_squares(fun, z0, c)
    theirs = _scipys(fun, z0, c, 1e-14)
    assert huber_cost(fun(ours)[0], c) <= huber_cost(fun(theirs)[0], c) * (1 + 1e-10)
    r, J = fun(ours)
    assert np.abs(J.T @ (huber_weights(r, c) * r)).max() < 1e-7


def test_a_direction_the_data_barely_fix_gets_no_long_last_step():
    """Two unknowns whose difference the data fix ten million times more weakly than their
    sum, beside a large constant residual: once the sum fits, the last (unevaluated) step
    would move the difference by 0.9 for a decrease of 1e-14 of the cost, and is not taken."""
    eps = 1e-7

    def fun(z):
        r = np.array([z[0] + z[1] - 2.0, eps * (z[0] - z[1] - 0.5), 1000.0])
        return r, np.array([[1.0, 1.0], [eps, -eps], [0.0, 0.0]])

    counted, calls = _counted(fun)
    z = robust_least_squares(counted, np.array([0.3, 0.7]), np.full(3, 1e6))
    assert z[0] + z[1] == pytest.approx(2.0, abs=1e-9)
    assert z[0] - z[1] == pytest.approx(-0.4, abs=1e-6)  # where it started, not 0.5
    assert len(calls) <= 4


def test_the_huber_curvature_drops_the_rows_beyond_the_threshold():
    """With ``huber_curvature`` the matrix counts only the rows inside their thresholds (the
    Huber cost is linear beyond), and the gradient stays the Huber cost's."""
    fun, c = _curve(1, 5)
    r, J = fun(np.array([2.0, -1.3, 0.5]))  # near the fit: the outliers stand out
    N, g, scale = _scaled_normal(r, J, c, huber_curvature=True)
    inside = np.abs(r) <= c
    assert 0 < inside.sum() < r.size
    Ji = J[inside]
    np.testing.assert_allclose(scale, np.linalg.norm(Ji, axis=0), rtol=1e-12)
    np.testing.assert_allclose(N * np.outer(scale, scale), Ji.T @ Ji, rtol=1e-12)
    np.testing.assert_allclose(g * scale, J.T @ (huber_weights(r, c) * r), rtol=1e-12)
