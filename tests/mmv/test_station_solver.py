from pathlib import Path

import numpy as np
import pytest

from mmv.calibration.crossval import leave_one_station_out
from mmv.dataset import load_dataset
from mmv.errors import InputError
from mmv.pipeline import Timings, corner_stations, observe, station_solver

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def arm():
    dataset = load_dataset(DATA / "regression_arm")
    obs = observe(dataset.groups, dataset, dataset.camera, Timings(), workers=1)
    return dataset, corner_stations(obs)


@pytest.mark.parametrize("method", ["park", "bm"])
def test_held_out_arm_views_are_predicted_to_a_pixel(arm, method):
    dataset, stations = arm
    loo = leave_one_station_out(stations, dataset.camera,
                                station_solver(method, dataset.camera, dataset))
    assert len(loo.stations) == len(stations) == 12
    # Corner noise ~0.05 px and robot noise 0.1 mm / 0.02 deg at 0.6 m: about a pixel.
    assert 0.05 < loo.rms_px < 2.0
    assert not any(h.failure for h in loo.stations)


def test_a_pan_tilt_group_missing_a_station_drops_out_of_the_paper_methods():
    dataset = load_dataset(DATA / "regression")
    obs = observe(dataset.groups, dataset, dataset.camera, Timings(), workers=1)
    stations = corner_stations(obs)
    solve = station_solver("lm", dataset.camera, dataset)
    X_all, _ = solve(stations)
    X_less, _ = solve(stations[1:])  # group 0 keeps two stations: it is left out
    assert not np.allclose(X_all, X_less)
    assert np.isfinite(X_less).all()


def test_unknown_method_is_refused():
    dataset = load_dataset(DATA / "regression")
    with pytest.raises(InputError, match="unknown method 'magic'"):
        station_solver("magic", dataset.camera, dataset)
