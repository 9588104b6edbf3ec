"""The shared checks every solver's input and result pass through (issue 9, item 4)."""

import cv2
import numpy as np
import pytest

from mmv.calibration.checks import (
    INPUT_TOLERANCE,
    RESULT_TOLERANCE,
    check_hand_eye,
    check_input_poses,
    check_motions_turn,
    rigid_defect,
)
from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, invert, matrix_from_rotvec
from mmv.errors import GeometryError
from mmv.sim.world import paper_hand_eye

X_GOOD = homogeneous(matrix_from_rotvec([0.4, -1.1, 0.7]), [80.0, -30.0, 55.0])


def _reflected(T):
    return T @ np.diag([-1.0, 1.0, 1.0, 1.0])


def _skewed(T, by):
    out = T.copy()
    out[0, 1] += by
    return out


def test_rigid_defect_names_each_problem():
    assert rigid_defect(X_GOOD, RESULT_TOLERANCE) == ""
    assert rigid_defect(np.full((4, 4), np.nan), RESULT_TOLERANCE) == "not finite (NaN or inf)"
    assert rigid_defect(_reflected(X_GOOD), RESULT_TOLERANCE) == "a reflection (det -1)"
    assert rigid_defect(_skewed(X_GOOD, 1e-4), RESULT_TOLERANCE).startswith(
        "not a rotation (max |R'R - I| = 1.")
    assert rigid_defect(_skewed(X_GOOD, 1e-4), INPUT_TOLERANCE) == ""
    assert rigid_defect(np.eye(3), RESULT_TOLERANCE) == "shape (3, 3), not (4, 4)"


def test_a_rigid_result_passes_unchanged():
    assert check_hand_eye(X_GOOD, "park") is X_GOOD


@pytest.mark.parametrize("X,match", [
    (np.full((4, 4), np.nan), r"park returned no valid result \(NaN or inf\).*try method"),
    (_reflected(X_GOOD), r"park returned a reflection \(det -1\): the stations' corner orders "
                         r"or poses disagree.*try method refine"),
    (_skewed(X_GOOD, 1e-3), r"park returned a matrix that is not a rotation"),
    (np.eye(4), r"park returned no solution \(identity rotation, zero translation\): the "
                r"motions are too small or degenerate"),
])
def test_unusable_results_are_geometry_errors(X, match):
    with pytest.raises(GeometryError, match=match):
        check_hand_eye(X, "park")


def test_advice_follows_the_method_or_the_caller():
    with pytest.raises(GeometryError, match=r"refine returned .*try method lm or park"):
        check_hand_eye(np.full((4, 4), np.nan), "refine")
    with pytest.raises(GeometryError, match=r"bm returned .*try method refine"):
        check_hand_eye(np.full((4, 4), np.nan), "bm")
    with pytest.raises(GeometryError, match=r"no valid result \(NaN or inf\).*; give more"):
        check_hand_eye(np.full((4, 4), np.nan), "park", advice="give more")


def test_input_poses_name_the_station():
    check_input_poses([("station 0 T_cam_board", _skewed(X_GOOD, 1e-4))], "tsai")
    with pytest.raises(GeometryError, match=r"tsai: station 3 T_cam_board is a reflection"):
        check_input_poses([("station 3 T_cam_board", _reflected(X_GOOD))], "tsai")
    with pytest.raises(GeometryError, match=r"lm: group 1 station 2 T_base_end is not finite"):
        check_input_poses([("group 1 station 2 T_base_end", np.full((4, 4), np.nan))], "lm")


def test_motions_about_fewer_than_two_axes_are_refused():
    pan_tilt = [T_base_end_from_angles(*np.radians(a)) for a in [(0, 0), (10, 0), (10, 10)]]
    check_motions_turn(pan_tilt, "park")
    with pytest.raises(GeometryError, match=r"park has no solution: the end does not turn"):
        check_motions_turn([pan_tilt[0]] * 4, "park")
    pitch_only = [T_base_end_from_angles(*np.radians(a)) for a in [(0, 0), (10, 0), (20, 0)]]
    with pytest.raises(GeometryError, match=r"horaud has no solution: .*single axis only"):
        check_motions_turn(pitch_only, "horaud")


def test_opencv_tsai_signals_failure_with_an_exact_identity():
    """What check_hand_eye relies on, in the OpenCV this product runs on: Tsai on motions of
    0.01 deg (too small for it, yet about two axes) returns R = I and t = 0 exactly."""
    X = paper_hand_eye()
    T_bb = X @ homogeneous(np.eye(3), [-75.0, -75.0, 600.0])
    T_be = [T_base_end_from_angles(*np.radians(a))
            for a in [(0, 0), (0.01, 0), (0.01, 0.01), (0, 0.01)]]
    T_cb = [invert(X) @ invert(T) @ T_bb for T in T_be]
    R, t = cv2.calibrateHandEye([T[:3, :3] for T in T_be], [T[:3, 3:] for T in T_be],
                                [T[:3, :3] for T in T_cb], [T[:3, 3:] for T in T_cb],
                                method=cv2.CALIB_HAND_EYE_TSAI)
    assert np.array_equal(R, np.eye(3)) and not np.any(t)


def test_the_stacked_input_check_passes_what_the_one_by_one_check_passes():
    """check_input_poses's stacked fast path says "rigid" only where rigid_defect finds
    nothing in each pose; anything else goes to the one-by-one check, which names it."""
    from mmv.calibration.checks import _all_rigid

    rng = np.random.default_rng(16)
    good = [homogeneous(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3))
            for _ in range(6)]
    assert _all_rigid(good, INPUT_TOLERANCE) and _all_rigid([], INPUT_TOLERANCE)
    mirrored = good[2].copy()
    mirrored[:3, 0] *= -1
    for bad in (_skewed(good[0], 1e-3), mirrored, np.full((4, 4), np.nan), np.eye(3)):
        poses = good[:3] + [bad] + good[3:]
        assert not _all_rigid(poses, INPUT_TOLERANCE)
        assert rigid_defect(bad, INPUT_TOLERANCE) or bad.shape != (4, 4)
    with pytest.raises(GeometryError, match=r"tsai: station 3 is a reflection"):
        check_input_poses([(f"station {i}", T) for i, T in
                           enumerate(good[:3] + [mirrored] + good[3:])], "tsai")
