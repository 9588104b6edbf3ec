import warnings

import numpy as np
import pytest

from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, invert, matrix_from_rotvec
from mmv.calibration.orientation import choose_orientations

CENTRE = np.array([75.0, 75.0, 0.0])  # a 6x6 board of 30 mm squares


def _turn(k_quarter: int) -> np.ndarray:
    """T_board_board': the board turned by k quarter turns about its centre's normal."""
    R = matrix_from_rotvec([0.0, 0.0, k_quarter * np.pi / 2])
    return homogeneous(R, CENTRE - R @ CENTRE)


def _arm_stations(rng, n):
    """True T_base_end and T_cam_board of an eye-in-hand arm over the whole roll circle."""
    X = homogeneous(matrix_from_rotvec([0.01, -0.02, 0.3]), np.array([-36.0, -58.0, 30.0]))
    T_base_board = homogeneous(np.eye(3), np.array([400.0, 0.0, 0.0]))
    ends, cams = [], []
    for _ in range(n):
        tilt = matrix_from_rotvec(np.radians(np.r_[rng.uniform(-30, 30, 2), 0.0]))
        R = tilt @ matrix_from_rotvec([0.0, 0.0, rng.uniform(0, 2 * np.pi)])
        T_cb = homogeneous(R, np.array([0.0, 0.0, 500.0]) - R @ CENTRE)
        cams.append(T_cb)
        ends.append(T_base_board @ invert(T_cb) @ invert(X))
    return ends, cams


def _candidates(cams, rng, n_orders):
    """Each station's candidate poses in a shuffled order; returns them and the truth's slot."""
    out, truth_slot = [], []
    for T in cams:
        order = rng.permutation(n_orders)
        step = 4 // n_orders
        out.append([T @ _turn(step * int(k)) for k in order])
        truth_slot.append(int(np.flatnonzero(order == 0)[0]))
    return out, truth_slot


@pytest.mark.parametrize("n_orders", [2, 4])
def test_arm_orders_are_recovered_over_the_whole_roll_circle(n_orders):
    rng = np.random.default_rng(n_orders)
    ends, cams = _arm_stations(rng, 12)
    cands, truth = _candidates(cams, rng, n_orders)
    choice = choose_orientations(ends, cands, angle_tolerance_deg=0.5, pitch_tolerance_mm=2.0)
    assert None not in choice.chosen, choice.reasons
    # One common relabelling of the board (any symmetric relabelling is as good): the turn
    # between the chosen and the true order is the same at every station.
    rel = [invert(cands[i][truth[i]]) @ cands[i][c] for i, c in enumerate(choice.chosen)]
    assert all(np.allclose(r, rel[0], atol=1e-6) for r in rel)


def test_pan_tilt_orders_with_encoder_noise():
    rng = np.random.default_rng(3)
    X = homogeneous(matrix_from_rotvec([2.8, 0.0, 0.0]), np.array([1.5, -27.6, 40.3]))
    T_base_board = T_base_end_from_angles(0, 0) @ X @ homogeneous(
        np.eye(3), np.array([0, 0, 600.0]) - CENTRE)
    ends, cams = [], []
    for p0, y0 in rng.uniform(-12, 12, (4, 2)):
        for p, y in [(p0, y0), (p0 + 10, y0), (p0 + 10, y0 + 10)]:
            true = T_base_end_from_angles(*np.radians([p, y]))
            cams.append(invert(X) @ invert(true) @ T_base_board)
            ends.append(T_base_end_from_angles(
                *np.radians(np.round(np.array([p, y]) / 0.036) * 0.036)))
    cands, truth = _candidates(cams, rng, 4)
    choice = choose_orientations(ends, cands, angle_tolerance_deg=0.5, pitch_tolerance_mm=2.0)
    assert None not in choice.chosen
    rel = [invert(cands[i][truth[i]]) @ cands[i][c] for i, c in enumerate(choice.chosen)]
    assert all(np.allclose(r, rel[0], atol=1e-6) for r in rel)


def test_a_known_station_anchors_the_others():
    rng = np.random.default_rng(8)
    ends, cams = _arm_stations(rng, 6)
    cands, truth = _candidates(cams, rng, 2)
    cands[0] = [cams[0]]  # a board_pose station: its order is known
    choice = choose_orientations(ends, cands, angle_tolerance_deg=0.5, pitch_tolerance_mm=2.0)
    assert list(choice.chosen[1:]) == truth[1:]


def test_motions_that_cannot_tell_the_orders_apart_are_refused():
    """Quarter turns about the board's own normal look the same under a half-turned order."""
    X = homogeneous(matrix_from_rotvec([0.1, 0.2, 0.3]), np.array([10.0, 20.0, 30.0]))
    T_cb0 = homogeneous(np.eye(3), np.array([0, 0, 500.0]) - CENTRE)
    T_base_board = np.eye(4)
    cams = [T_cb0, T_cb0 @ _turn(1)]
    ends = [T_base_board @ invert(T) @ invert(X) for T in cams]
    cands = [[T, T @ _turn(2)] for T in cams]
    choice = choose_orientations(ends, cands, angle_tolerance_deg=0.5, pitch_tolerance_mm=2.0)
    assert choice.chosen.count(None) == 1
    refused = choice.reasons[choice.chosen.index(None)]
    assert "about equally well" in refused


def test_a_station_whose_motions_fit_no_order_is_refused():
    rng = np.random.default_rng(11)
    ends, cams = _arm_stations(rng, 8)
    cands, _ = _candidates(cams, rng, 2)
    ends[5] = ends[5] @ homogeneous(matrix_from_rotvec([0.0, 0.3, 0.0]), np.zeros(3))
    choice = choose_orientations(ends, cands, angle_tolerance_deg=0.5, pitch_tolerance_mm=2.0)
    assert choice.chosen[5] is None and "disagree" in choice.reasons[5]
    assert sum(c is None for c in choice.chosen) == 1


def test_one_order_each_is_taken_as_it_is():
    rng = np.random.default_rng(0)
    ends, cams = _arm_stations(rng, 3)
    choice = choose_orientations(ends, [[T] for T in cams], 0.5, 2.0)
    assert choice.chosen == (0, 0, 0)


def test_the_median_without_self_is_numpys_nanmedian():
    # Checked against np.nanmedian of the same scores with each station's own row NaN, which
    # _grow used before: ties, NaN scores, impossible pairs (1e12) and lone stations included.
    from mmv.calibration.orientation import _median_without_self

    rng = np.random.default_rng(7)
    for trial in range(500):
        n, k = int(rng.integers(1, 22)), int(rng.integers(1, 5))
        done = np.sort(rng.choice(n, int(rng.integers(1, n + 1)), replace=False))
        rows = np.round(rng.exponential(1.0, (len(done), n, k)), trial % 3)
        rows[rng.random(rows.shape) < 0.1] = 1e12
        rows[rng.random(rows.shape) < 0.05] = np.nan
        stacked = np.where((done[:, None] != np.arange(n))[:, :, None], rows, np.nan)
        with warnings.catch_warnings():  # all-NaN columns: a lone station
            warnings.simplefilter("ignore", RuntimeWarning)
            expected = np.nanmedian(stacked, axis=0)
        np.testing.assert_array_equal(_median_without_self(rows, done), expected)
