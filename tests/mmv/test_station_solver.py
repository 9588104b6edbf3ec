from pathlib import Path

import numpy as np
import pytest

from mmv.errors import InputError
from mmv.session import Session

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def arm():
    return Session.open(DATA / "regression_arm", workers=1)


@pytest.mark.parametrize("method", ["park", "bm"])
def test_held_out_arm_views_are_predicted_to_a_pixel(arm, method):
    loo = arm.leave_one_out(method)
    assert len(loo.stations) == len(arm.stations) == 12
    # Corner noise ~0.05 px and robot noise 0.1 mm / 0.02 deg at 0.6 m: about a pixel.
    assert 0.05 < loo.rms_px < 2.0
    assert not any(h.failure for h in loo.stations)


def test_a_pan_tilt_group_missing_a_station_drops_out_of_the_paper_methods():
    session = Session.open(DATA / "regression", workers=1)
    stations = session.stations
    solve = session.station_solver("lm")
    X_all, _ = solve(stations)
    X_less, _ = solve(stations[1:])  # group 0 keeps two stations: it is left out
    assert not np.allclose(X_all, X_less)
    assert np.isfinite(X_less).all()


def test_unknown_method_is_refused():
    session = Session.open(DATA / "regression", workers=1)
    with pytest.raises(InputError, match="unknown method 'magic'"):
        session.station_solver("magic")


def test_every_method_solves_through_the_session_and_refine_carries_its_covariance():
    from mmv.calibration.methods import METHOD_NAMES

    session = Session.open(DATA / "regression_arm", workers=1)
    for name in METHOD_NAMES:
        result = session.solve(name)
        assert result.method == name and np.isfinite(result.X).all()
        assert (result.covariance is not None) == (name == "refine")
    assert session.solve("refine").refinement.covariance.shape == (6, 6)
