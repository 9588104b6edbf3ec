"""The chi-square tail and its inverse against scipy.special's."""

import numpy as np
import pytest
from scipy.special import chdtrc, chdtri

from mmv.calibration.chi2 import chi2_isf, chi2_sf


@pytest.mark.parametrize("dof", [0.7, 1.0, 2.0, 5.5, 20.0, 107.3, 900.0])
def test_the_tail_is_scipys(dof):
    for x in np.r_[0.0, np.geomspace(1e-3, 50 * dof, 40)]:
        expected = chdtrc(dof, x)
        got = chi2_sf(dof, x)
        assert got == pytest.approx(expected, rel=1e-10, abs=1e-300)


@pytest.mark.parametrize("dof", [0.7, 2.0, 7.0, 63.5, 400.0])
@pytest.mark.parametrize("p", [0.5, 1e-2, 1e-5, 1e-9])
def test_the_quantile_inverts_the_tail(dof, p):
    x = chi2_isf(dof, p)
    assert x == pytest.approx(chdtri(dof, p), rel=1e-9)
    assert chi2_sf(dof, x) == pytest.approx(p, rel=1e-8)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="dof > 0"):
        chi2_sf(0.0, 1.0)
    with pytest.raises(ValueError, match="0 < p < 1"):
        chi2_isf(3.0, 1.0)
