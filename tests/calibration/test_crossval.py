import numpy as np
import pytest

from mmv.calibration.crossval import leave_one_station_out
from mmv.calibration.opencv_handeye import solve_opencv
from mmv.calibration.refine import refine_hand_eye
from mmv.calibration.screening import board_from
from mmv.calibration.stations import JointPrior
from mmv.errors import GeometryError

from .conftest import ARM_BOARD, ARM_CAMERA, arm_stations


def _park(train):
    X = solve_opencv([s.T_base_end for s in train], [s.T_cam_board for s in train], "park")
    return X, board_from(train, X)


PRIOR = JointPrior.from_platform(None, rotation_precision_deg=0.02,
                                 translation_precision_mm=0.1)


def _refine(train):
    res = refine_hand_eye(train, ARM_CAMERA, PRIOR)
    return res.X, res.T_base_board


@pytest.mark.parametrize("solve", [_park, _refine])
def test_exact_data_predicts_every_held_out_view_exactly(solve):
    loo = leave_one_station_out(arm_stations(8, 1), ARM_CAMERA, solve)
    assert len(loo.stations) == 8 and loo.rms_px < 1e-6
    assert all(h.n_corners == ARM_BOARD.n_corners and not h.failure for h in loo.stations)


def test_a_wrong_robot_reading_shows_in_its_own_prediction():
    loo = leave_one_station_out(arm_stations(8, 2, bad=3), ARM_CAMERA, _park)
    rms = [h.prediction_rms_px for h in loo.stations]
    assert int(np.argmax(rms)) == 3 and rms[3] > 1.0


def test_a_failed_solve_is_recorded_on_the_held_out_station():
    def failing(train):
        raise GeometryError("no solution here")

    loo = leave_one_station_out(arm_stations(4, 3), ARM_CAMERA, failing)
    assert np.isnan(loo.rms_px)
    assert all(np.isnan(h.prediction_rms_px) and h.failure == "no solution here"
               for h in loo.stations)


def test_jackknife_sigma_of_known_solves():
    from mmv.calibration.crossval import jackknife_sigma
    from mmv.calibration.geometry import homogeneous, matrix_from_rotvec

    Xs = [homogeneous(matrix_from_rotvec([0.0, 0.0, np.radians(a)]), np.array([a, 0.0, 0.0]))
          for a in (0.0, 1.0, 2.0)]
    rot_deg, trans_mm = jackknife_sigma(Xs, Xs[0])
    # (n - 1) / n * sum (x - mean)^2 = 2/3 * 2 for the values 0, 1, 2.
    np.testing.assert_allclose(rot_deg, [0.0, 0.0, np.sqrt(4 / 3)], atol=1e-12)
    np.testing.assert_allclose(trans_mm, [np.sqrt(4 / 3), 0.0, 0.0], atol=1e-12)
    assert np.isnan(jackknife_sigma(Xs[:1], Xs[0])[0]).all()


def test_leave_one_out_spread_matches_the_spread_over_sessions():
    """Park on noisy robot readings: the jackknife over held-out stations estimates the
    error a session has (RMS over 12 sessions, within their scatter)."""
    from .conftest import ARM_X

    jack, errors = [], []
    for seed in range(12):
        stations = arm_stations(16, 100 + seed, robot_noise=(0.03, 0.3))
        loo = leave_one_station_out(stations, ARM_CAMERA, _park)
        jack.append(np.r_[loo.jackknife_sigma_rotation_deg, loo.jackknife_sigma_translation_mm])
        X, _ = _park(stations)
        errors.append(X[:3, 3] - ARM_X[:3, 3])
    ratio = np.sqrt(np.mean(np.array(jack)[:, 3:] ** 2) / np.mean(np.array(errors) ** 2))
    assert 0.6 < ratio < 1.6
    assert loo.stations[0].X is not None


def test_too_many_folds_name_the_parameter_not_a_flag():
    """The library names its parameter; the CLI maps it to --cross-validate."""
    from mmv.calibration.crossval import cross_validate
    from mmv.errors import ParameterError

    full = type("Full", (), {"stations": ()})()
    with pytest.raises(ParameterError, match=r"^k=9: cross-validation needs 2 <= k") as e:
        cross_validate([], None, None, 9, full)
    assert e.value.for_flag("--cross-validate").startswith("--cross-validate 9: ")
