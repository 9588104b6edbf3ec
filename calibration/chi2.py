"""The chi-square distribution's tail and its inverse, for the refinement's rejection tests.

``chi2_sf(dof, x)`` is ``P(X > x)`` for ``X`` chi-square on ``dof`` (any positive real)
degrees of freedom: the regularised upper incomplete gamma function ``Q(dof / 2, x / 2)``, by
its power series below ``a + 1`` and its continued fraction (modified Lentz) above, to about
1e-14. ``chi2_isf(dof, p)`` inverts it by bisection in x. scipy.special has both (``chdtrc``,
``chdtri``) but costs 0.1-0.45 s to import, more than a pan/tilt refinement takes.
"""

from __future__ import annotations

import math

_EPS = 1e-15
_TINY = 1e-300
_MAX_TERMS = 10_000


def _upper_gamma_q(a: float, x: float) -> float:
    """Regularised upper incomplete gamma ``Q(a, x) = Gamma(a, x) / Gamma(a)``, a > 0."""
    if x <= 0:
        return 1.0
    log_front = a * math.log(x) - x - math.lgamma(a)
    if x < a + 1:
        # P(a, x) = x^a e^-x / Gamma(a + 1) * sum_n x^n / ((a + 1) ... (a + n)).
        term = total = 1.0 / a
        ap = a
        for _ in range(_MAX_TERMS):
            ap += 1
            term *= x / ap
            total += term
            if abs(term) < abs(total) * _EPS:
                break
        return max(0.0, 1.0 - total * math.exp(log_front))
    # Q(a, x) = x^a e^-x / Gamma(a) * 1 / (x + 1 - a - 1 (1 - a) / (x + 3 - a - ...)).
    b = x + 1 - a
    c = 1 / _TINY
    d = 1 / b
    h = d
    for i in range(1, _MAX_TERMS):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = _TINY if abs(d) < _TINY else d
        c = b + an / c
        c = _TINY if abs(c) < _TINY else c
        d = 1 / d
        delta = d * c
        h *= delta
        if abs(delta - 1) < _EPS:
            break
    return math.exp(log_front) * h


def chi2_sf(dof: float, x: float) -> float:
    """``P(X > x)``, X chi-square on ``dof`` > 0 degrees of freedom."""
    if dof <= 0:
        raise ValueError(f"chi-square needs dof > 0, got {dof}")
    return _upper_gamma_q(dof / 2, x / 2)


def chi2_isf(dof: float, p: float) -> float:
    """The ``x`` with ``P(X > x) = p`` (0 < p < 1), X chi-square on ``dof`` > 0."""
    if not 0 < p < 1:
        raise ValueError(f"chi-square quantile needs 0 < p < 1, got {p}")
    lo, hi = 0.0, max(2.0 * dof, 1.0)
    while chi2_sf(dof, hi) > p:
        lo, hi = hi, 2 * hi
    for _ in range(200):
        mid = (lo + hi) / 2
        if chi2_sf(dof, mid) > p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return (lo + hi) / 2
