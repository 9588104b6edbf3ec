import numpy as np
import pytest

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.crossval import leave_one_station_out
from mmv.calibration.geometry import invert, matrix_from_rotvec, transform
from mmv.calibration.opencv_handeye import solve_opencv
from mmv.calibration.refine import CornerStation, JointPrior, board_from, refine_hand_eye
from mmv.errors import GeometryError

CAMERA = CameraModel((640, 480), np.array([[560.0, 0, 319.5], [0, 560.0, 239.5], [0, 0, 1]]),
                     np.array([-0.1, 0.05, 0, 0, 0]))
BOARD = Board((9, 6), 25.0)
X_TRUE = transform(matrix_from_rotvec([0.01, -0.02, 0.3]), np.array([-36.0, -58.0, 30.0]))


def _stations(n: int, seed: int, bad: int | None = None) -> list[CornerStation]:
    """Exact arm stations over the roll circle; ``bad``'s robot reading is 2 mm off."""
    rng = np.random.default_rng(seed)
    p = BOARD.corners_mm()
    centre = p.mean(axis=0)
    T_base_board = transform(np.eye(3), np.array([400.0, 0.0, 0.0]))
    out = []
    for i in range(n):
        tilt = matrix_from_rotvec(np.radians(np.r_[rng.uniform(-25, 25, 2), 0.0]))
        R = tilt @ matrix_from_rotvec([0.0, 0.0, rng.uniform(0, 2 * np.pi)])
        T_cb = transform(R, np.array([0.0, 0.0, 450.0]) - R @ centre)
        T_be = T_base_board @ invert(T_cb) @ invert(X_TRUE)
        q = project_from(T_cb, p, CAMERA)
        if i == bad:
            T_be = T_be @ transform(np.eye(3), np.array([2.0, 0.0, 0.0]))
        out.append(CornerStation(0, i, q, p, None, T_be, T_cb))
    return out


def _park(train):
    X = solve_opencv([s.T_base_end for s in train], [s.T_cam_board for s in train], "park")
    return X, board_from(train, X)


PRIOR = JointPrior.from_platform(None, rotation_precision_deg=0.02,
                                 translation_precision_mm=0.1)


def _refine(train):
    res = refine_hand_eye(train, CAMERA, PRIOR)
    return res.X, res.T_base_board


@pytest.mark.parametrize("solve", [_park, _refine])
def test_exact_data_predicts_every_held_out_view_exactly(solve):
    loo = leave_one_station_out(_stations(8, 1), CAMERA, solve)
    assert len(loo.stations) == 8 and loo.rms_px < 1e-6
    assert all(h.n_corners == BOARD.n_corners and not h.failure for h in loo.stations)


def test_a_wrong_robot_reading_shows_in_its_own_prediction():
    loo = leave_one_station_out(_stations(8, 2, bad=3), CAMERA, _park)
    rms = [h.prediction_rms_px for h in loo.stations]
    assert int(np.argmax(rms)) == 3 and rms[3] > 1.0


def test_a_failed_solve_is_recorded_on_the_held_out_station():
    def failing(train):
        raise GeometryError("no solution here")

    loo = leave_one_station_out(_stations(4, 3), CAMERA, failing)
    assert np.isnan(loo.rms_px)
    assert all(np.isnan(h.prediction_rms_px) and h.failure == "no solution here"
               for h in loo.stations)
