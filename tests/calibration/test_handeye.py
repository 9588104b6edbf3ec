"""The paper's screening and least squares, and the OpenCV adapter, against known answers."""

from dataclasses import replace

import numpy as np
import pytest

from mmv.calibration.geometry import (
    T_base_end_from_angles,
    homogeneous,
    invert,
    matrix_from_rotvec,
    rotation_error_rad,
)
from mmv.calibration.handeye import (
    inside_runs,
    motion_angle_differences,
    robot_screening,
    screen_angles,
    screen_group,
    solve_paper,
)
from mmv.calibration.opencv_handeye import OPENCV_METHODS, solve_opencv
from mmv.calibration.results import GroupPoses
from mmv.errors import GeometryError, InputError
from mmv.sim.world import paper_hand_eye

DELTA = np.radians(0.036)

# docs/method.md, paper Table 1: (theta_B1, theta_B2) per group, theta_A = 10.008 deg throughout.
TABLE_1 = [(9.9364, 10.0355), (9.9364, 9.9364), (9.7012, 9.9861), (9.8363, 10.1010),
           (10.0683, 10.0026), (10.0355, 10.0026), (9.8697, 10.0026)]


def test_paper_table_1_keeps_groups_1_2_5_6():
    theta_A = np.radians([10.008, 10.008])
    kept = [i + 1 for i, b in enumerate(TABLE_1)
            if screen_angles(theta_A, np.radians(b), DELTA)[0]]
    assert kept == [1, 2, 5, 6]


def test_screening_interval_and_reason():
    kept, intervals, reason = screen_angles(np.radians([10.008, 10.008]),
                                            np.radians([9.7012, 9.9861]), DELTA)
    assert not kept
    assert intervals[0] == pytest.approx((9.936, 10.080))
    assert "theta_B1 = 9.7012 deg outside (9.9360, 10.0800)" in reason
    assert "theta_B2" not in reason


def _groups(X, T_base_board, starts_deg, alpha=10.0, beta=10.0, angle_noise_deg=0.0,
            rng=None):
    """Groups of the capture protocol with exact camera poses (optionally noisy encoders)."""
    groups = []
    for i, (p0, y0) in enumerate(starts_deg):
        true = [(p0, y0), (p0 + alpha, y0), (p0 + alpha, y0 + beta)]
        T_cb = tuple(invert(X) @ invert(T_base_end_from_angles(*np.radians(a))) @ T_base_board
                     for a in true)
        read = [np.array(a) + (rng.normal(0, angle_noise_deg, 2) if rng else 0) for a in true]
        T_be = tuple(T_base_end_from_angles(*np.radians(a)) for a in read)
        groups.append(GroupPoses(i, T_be, T_cb, DELTA))
    return groups


STARTS = [(-8, -10), (-3, 2), (2, -6), (-10, 4), (0, 0), (5, -2), (-6, -4)]


@pytest.fixture
def scene():
    X = paper_hand_eye()
    T_base_board = X @ homogeneous(np.eye(3), [-75.0, -75.0, 600.0])
    return X, T_base_board


@pytest.mark.parametrize("method", ["bm", "lm", "cm"])
def test_paper_methods_exact_on_noise_free_data(scene, method):
    X, T_bb = scene
    res = solve_paper(_groups(X, T_bb, STARTS), method)
    np.testing.assert_allclose(res.X, X, atol=1e-9)
    assert all(v.kept for v in res.verdicts)


@pytest.mark.parametrize("method", sorted(set(OPENCV_METHODS) - {"andreff", "li"}))
def test_opencv_methods_exact_on_noise_free_data(scene, method):
    X, T_bb = scene
    groups = _groups(X, T_bb, STARTS)
    X_est = solve_opencv([T for g in groups for T in g.T_base_end],
                         [T for g in groups for T in g.T_cam_board], method)
    np.testing.assert_allclose(X_est, X, atol=1e-9)


def test_opencv_adapter_frame_conventions():
    """A hand-eye with a large lever arm, not the identity-like one: cam2gripper is T_end_cam,
    so the adapter must return X itself, not its inverse nor its transpose."""
    X = homogeneous(matrix_from_rotvec([0.4, -1.1, 0.7]), [80.0, -30.0, 55.0])
    T_bb = homogeneous(matrix_from_rotvec([0.1, 0.2, -0.3]), [40.0, -20.0, 700.0])
    groups = _groups(X, T_bb, STARTS[:3])
    X_est = solve_opencv([T for g in groups for T in g.T_base_end],
                         [T for g in groups for T in g.T_cam_board], "park")
    np.testing.assert_allclose(X_est, X, atol=1e-9)
    assert np.abs(X_est - invert(X)).max() > 1.0


def test_andreff_on_pure_rotations_is_a_clear_error(scene):
    X, T_bb = scene
    groups = _groups(X, T_bb, STARTS)
    with pytest.raises(GeometryError, match="andreff returned no valid result"):
        solve_opencv([T for g in groups for T in g.T_base_end],
                     [T for g in groups for T in g.T_cam_board], "andreff")


def test_opencv_needs_three_stations(scene):
    X, T_bb = scene
    g = _groups(X, T_bb, STARTS[:1])[0]
    with pytest.raises(GeometryError, match="at least 3 stations"):
        solve_opencv(list(g.T_base_end[:2]), list(g.T_cam_board[:2]), "park")
    with pytest.raises(InputError, match="unknown method 'magic'"):
        solve_opencv(list(g.T_base_end), list(g.T_cam_board), "magic")
    with pytest.raises(InputError, match="bm is not one of OpenCV's methods"):
        solve_opencv(list(g.T_base_end), list(g.T_cam_board), "bm")


def test_cm_uses_the_requested_group(scene):
    X, T_bb = scene
    groups = _groups(X, T_bb, STARTS)
    assert solve_paper(groups, "cm", group=5).used_groups == (5,)
    assert solve_paper(groups, "cm").used_groups == (0,)
    with pytest.raises(InputError, match=r"group=9: no such group"):
        solve_paper(groups, "cm", group=9)


def test_every_group_screened_out_says_interval_and_suggests_lm(scene):
    X, T_bb = scene
    rng = np.random.default_rng(0)
    groups = _groups(X, T_bb, STARTS[:2], angle_noise_deg=0.5, rng=rng)
    with pytest.raises(GeometryError, match=r"theta_A \+- 0.0720 deg.*try method lm"):
        solve_paper(groups, "bm")
    assert solve_paper(groups, "lm").used_groups == (0, 1)


def test_group_without_camera_poses_is_dropped_with_reason(scene):
    X, T_bb = scene
    groups = _groups(X, T_bb, STARTS[:3])
    broken = GroupPoses(1, groups[1].T_base_end, None, DELTA, "station 2: board not found")
    groups[1] = broken
    res = solve_paper(groups, "bm")
    assert res.used_groups == (0, 2)
    v = screen_group(broken)
    assert not v.kept and v.theta_B_deg is None and "board not found" in v.reason
    np.testing.assert_allclose(res.X, X, atol=1e-9)
    with pytest.raises(GeometryError, match="cannot be used: station 2"):
        solve_paper(groups, "cm", group=1)


def test_single_axis_motions_are_degenerate(scene):
    X, T_bb = scene
    groups = _groups(X, T_bb, STARTS[:2], beta=0.0)
    with pytest.raises(GeometryError, match="same axis or not at all"):
        solve_paper(groups, "lm")


def test_noisy_encoders_give_bounded_errors(scene):
    """Encoder noise of 0.01 deg, exact images: every method within 0.2 deg and 5 mm."""
    X, T_bb = scene
    rng = np.random.default_rng(11)
    groups = _groups(X, T_bb, STARTS, angle_noise_deg=0.01, rng=rng)
    for method in ("lm", "cm"):
        res = solve_paper(groups, method)
        assert np.degrees(rotation_error_rad(res.X[:3, :3], X[:3, :3])) < 0.2
        assert np.linalg.norm(res.X[:3, 3] - X[:3, 3]) < 5.0


# Median errors over ten simulated sessions (poses from PnP on corners with 0.05 px noise,
# encoders of 0.036 deg, motion error 0.01 deg): measured 0.10-0.54 deg and 1.5-5 mm for the
# linear methods; Tsai's rotation is poorer (1.6 deg) and Daniilidis is not usable here
# (median 23 deg: OpenCV's dual-quaternion solver breaks down on small pure rotations).
NOISY_MEDIAN_BOUNDS = {  # method: (rotation deg, translation mm)
    "bm": (1.0, 6.0), "lm": (0.3, 6.0), "cm": (1.5, 12.0), "tsai": (4.0, 4.0),
    "park": (0.3, 4.0), "horaud": (0.3, 4.0), "daniilidis": (90.0, 400.0),
}


def test_noisy_sessions_every_method_within_its_bound(tmp_path):
    from mmv.calibration.solve import solve_poses as solve
    from mmv.formats.dataset import load_dataset
    from mmv.formats.records import pose_from_json
    from mmv.pipeline import Timings, group_poses, observe
    from mmv.sim.world import SimConfig
    from mmv.sim.writer import simulate_session

    errors = {m: [] for m in NOISY_MEDIAN_BOUNDS}
    for seed in range(10):
        folder = tmp_path / str(seed)
        truth = simulate_session(SimConfig(poses_only=True, corner_noise_px=0.05,
                                           measure_triples=0, seed=seed), folder)
        X = pose_from_json(truth["hand_eye"])
        ds = load_dataset(folder)
        groups = group_poses(observe(ds.groups, ds, ds.camera, Timings()), ds.precision_deg)
        for method in errors:
            try:
                X_est = solve(groups, method).X
            except GeometryError:
                continue  # bm with every group screened out: counted below
            errors[method].append((np.degrees(rotation_error_rad(X_est[:3, :3], X[:3, :3])),
                                   np.linalg.norm(X_est[:3, 3] - X[:3, 3])))
    assert len(errors["bm"]) >= 7
    for method, (rot_bound, trans_bound) in NOISY_MEDIAN_BOUNDS.items():
        rot, trans = np.median(np.array(errors[method]), axis=0)
        assert rot < rot_bound and trans < trans_bound, (method, rot, trans)


# Inputs that make a solver fail (issue 9, item 4): each must end in a GeometryError naming
# the method, never a traceback nor a reflection handed on to the summary.

def _with_station(groups, g, s, T_new):
    """A copy of ``groups`` with station s of group g seeing the board at ``T_new(T)``."""
    out = list(groups)
    T_cb = list(out[g].T_cam_board)
    T_cb[s] = T_new(T_cb[s])
    out[g] = GroupPoses(out[g].index, out[g].T_base_end, tuple(T_cb), DELTA)
    return out


def _nan(T):
    return T * np.nan


def _reflect(T):
    return T @ np.diag([-1.0, 1.0, 1.0, 1.0])


def _turned_half(T):
    """The board seen with its corner order reversed along y: a proper rotation by pi."""
    return T @ np.diag([1.0, -1.0, -1.0, 1.0])


def _flat(groups):
    return [T for g in groups for T in g.T_base_end], [T for g in groups for T in g.T_cam_board]


@pytest.mark.parametrize("method", ["bm", "lm", "cm"])
@pytest.mark.parametrize("bad,match", [
    (_nan, r"{m}: group 0 station 1 T_cam_board is not finite"),
    (_reflect, r"{m}: group 0 station 1 T_cam_board is a reflection \(det -1\)"),
])
def test_paper_methods_refuse_unusable_poses(scene, method, bad, match):
    X, T_bb = scene
    groups = _with_station(_groups(X, T_bb, STARTS[:3]), 0, 1, bad)
    with pytest.raises(GeometryError, match=match.format(m=method)):
        solve_paper(groups, method)


@pytest.mark.parametrize("method", ["bm", "lm", "cm"])
def test_paper_methods_on_identical_stations_name_the_method(scene, method):
    X, T_bb = scene
    g = _groups(X, T_bb, STARTS[:1])[0]
    same = GroupPoses(0, (g.T_base_end[0],) * 3, (g.T_cam_board[0],) * 3, DELTA)
    with pytest.raises(GeometryError, match=rf"^{method}: .*not at all"):
        solve_paper([same], method)


@pytest.mark.parametrize("method", sorted(OPENCV_METHODS))
@pytest.mark.parametrize("case,match", [
    ("identical", r"{m} has no solution: the end does not turn between stations"),
    ("nan", r"{m}: station 4 T_cam_board is not finite"),
    ("reflected", r"{m}: station 4 T_cam_board is a reflection"),
])
def test_opencv_methods_refuse_degenerate_or_unusable_input(scene, method, case, match):
    X, T_bb = scene
    groups = _groups(X, T_bb, STARTS)
    if case == "identical":
        T_be, T_cb = [groups[0].T_base_end[0]] * 9, [groups[0].T_cam_board[0]] * 9
    else:
        T_be, T_cb = _flat(_with_station(groups, 1, 1, _nan if case == "nan" else _reflect))
    with pytest.raises(GeometryError, match=match.format(m=method)):
        solve_opencv(T_be, T_cb, method)


def test_park_on_a_station_in_another_corner_order_is_a_reflection_error(scene):
    """One board seen turned by pi (its corners in the other order): OpenCV's Park returns a
    reflection (det -1), the crash of issue 9; now an error naming it and what to try."""
    X, T_bb = scene
    T_be, T_cb = _flat(_with_station(_groups(X, T_bb, STARTS), 0, 2, _turned_half))
    with pytest.raises(GeometryError, match=r"park returned a reflection \(det -1\): the "
                                            r"stations' corner orders or poses disagree"):
        solve_opencv(T_be, T_cb, "park")


@pytest.mark.parametrize("method,match", [
    ("tsai", r"tsai returned no solution \(identity rotation, zero translation\)"),
    ("park", r"park returned a matrix that is not a rotation"),
])
def test_opencv_on_tiny_motions_is_refused(scene, method, match):
    """Motions of 0.01 deg about two axes: Tsai answers the identity (its failure value),
    Park a matrix that is not a rotation; both are refused."""
    X, T_bb = scene
    T_be = [T_base_end_from_angles(*np.radians(a))
            for a in [(0, 0), (0.01, 0), (0.01, 0.01), (0, 0.01)]]
    T_cb = [invert(X) @ invert(T) @ T_bb for T in T_be]
    with pytest.raises(GeometryError, match=match):
        solve_opencv(T_be, T_cb, method)


def test_shah_robot_world_solver_is_exact_on_exact_arm_data():
    from mmv.calibration.opencv_handeye import solve_opencv

    from .conftest import ARM_X, arm_stations

    stations = arm_stations(8, 1)
    X = solve_opencv([s.T_base_end for s in stations], [s.T_cam_board for s in stations],
                     "shah")
    np.testing.assert_allclose(X, ARM_X, atol=1e-9)


@pytest.mark.parametrize("eye_to_hand", [False, True])
def test_li_is_exact_on_exact_simulated_arm_sessions(eye_to_hand):
    """OpenCV's Li on the simulator's arm views (tilted all round the board). On the rolls
    about one axis of ``arm_stations`` its translation is 200 mm off although its rotation is
    exact: OpenCV's solver, documented in docs/conventions.md (Methods)."""
    from mmv.calibration.opencv_handeye import solve_opencv
    from mmv.sim.synthetic import capture_protocol
    from mmv.sim.world import Scene, SimConfig

    cfg = SimConfig(arm=True, groups=4, poses_only=True, seed=2, eye_to_hand=eye_to_hand,
                    arm_translation_noise_mm=0.0, arm_rotation_noise_deg=0.0)
    scene = Scene(cfg)
    protocol = capture_protocol(cfg, scene, np.random.default_rng(2))
    groups = [protocol.triple() for _ in range(cfg.groups)]
    views = [s for g in groups for s in g]
    X = solve_opencv([s.T_view for s in views], [s.T_cam_board for s in views], "li")
    np.testing.assert_allclose(X, scene.X, atol=1e-9)


def test_li_on_pure_rotations_is_a_clear_error(scene):
    """OpenCV's Li is singular on a pan/tilt module's motions: refused with the reason."""
    X, T_bb = scene
    T_be = [T_base_end_from_angles(*np.radians(a)) for a in [(0, 0), (8, 0), (8, 8), (0, 8)]]
    T_cb = [invert(X) @ invert(T) @ T_bb for T in T_be]
    with pytest.raises(GeometryError, match="Li fails on pure rotations"):
        solve_opencv(T_be, T_cb, "li")


def _robot_groups(scene, n_groups, noise_deg, seed=0):
    """Groups of three robot stations whose readings turn by noise_deg (std per axis)."""
    X, T_base_board = scene
    rng = np.random.default_rng(seed)
    groups = []
    for g in range(n_groups):
        true = [T_base_end_from_angles(*np.radians(rng.uniform(-20, 20, 2))) for _ in range(3)]
        T_cb = tuple(invert(X) @ invert(T) @ T_base_board for T in true)
        read = tuple(T @ homogeneous(matrix_from_rotvec(np.radians(rng.normal(0, noise_deg, 3))),
                                     np.zeros(3)) for T in true)
        groups.append(GroupPoses(g, read, T_cb, np.radians(0.001)))
    return groups


def test_a_robot_screening_interval_is_never_narrower_than_its_motions_spread(scene):
    groups = _robot_groups(scene, 6, 0.1)
    declared = np.radians(0.001)
    s = robot_screening(groups, declared)
    assert s.motions == 12 and s.from_spread
    d = motion_angle_differences(groups)
    # 2 delta is three robust sigmas of the motions' theta_B - theta_A: most motions inside.
    assert 2 * s.delta_rad == pytest.approx(3 * s.spread_rad)
    assert np.mean(np.abs(d) < 2 * s.delta_rad) > 0.8
    with pytest.raises(GeometryError, match="every group was screened out"):
        solve_paper(groups, "bm")
    screened = [replace(g, precision_rad=s.delta_rad) for g in groups]
    assert len(solve_paper(screened, "bm").used_groups) >= 4


def test_a_wide_declared_precision_stands(scene):
    groups = _robot_groups(scene, 6, 0.01)
    s = robot_screening(groups, np.radians(1.0))
    assert not s.from_spread and s.delta_rad == pytest.approx(np.radians(1.0))


def test_too_few_robot_motions_are_not_screened(scene):
    groups = _robot_groups(scene, 2, 0.1)
    s = robot_screening(groups, np.radians(0.001))
    assert s.delta_rad is None and s.motions == 4
    v = screen_group(replace(groups[0], precision_rad=np.inf))
    assert v.kept and v.interval_deg == () and v.reason.startswith("not screened")


def test_bm_keeps_a_robot_groups_runs_of_motions_inside_their_interval(scene):
    """One long robot group (eight stations), one motion turned 1 deg off: the paper's
    verdict drops the group; bm uses its runs of two or more motions inside."""
    X, T_base_board = scene
    rng = np.random.default_rng(4)
    true = [T_base_end_from_angles(*np.radians(rng.uniform(-30, 30, 2))) for _ in range(8)]
    T_cb = [invert(X) @ invert(T) @ T_base_board for T in true]
    read = list(true)
    # Station 2's reading turned: motions 1->2 and 2->3 are off, 0->1 and 3->7 are not.
    read[2] = true[2] @ homogeneous(matrix_from_rotvec(np.radians([1.0, 0.0, 0.0])), np.zeros(3))
    group = GroupPoses(0, tuple(read), tuple(T_cb), np.radians(0.05))
    v = screen_group(group)
    assert not v.kept
    runs = inside_runs(group, v)
    assert [len(r.T_base_end) for r in runs] == [5]  # stations 3..7
    result = solve_paper([group], "bm")
    assert result.used_groups == (0,)
    assert np.degrees(rotation_error_rad(result.X[:3, :3], X[:3, :3])) < 1e-6


def test_a_pan_tilt_group_with_a_motion_outside_is_dropped_whole(scene):
    X, T_base_board = scene
    (group,) = _groups(X, T_base_board, [(0, 0)])
    T_be = list(group.T_base_end)
    T_be[2] = T_be[2] @ homogeneous(matrix_from_rotvec(np.radians([0.0, 1.0, 0.0])), np.zeros(3))
    group = replace(group, T_base_end=tuple(T_be))
    v = screen_group(group)
    assert not v.kept and inside_runs(group, v) == []


def test_bm_is_judged_on_the_stations_it_used_not_on_those_its_runs_left_out(scene):
    from mmv.calibration.solve import solve_poses

    X, T_base_board = scene
    rng = np.random.default_rng(5)
    true = [T_base_end_from_angles(*np.radians(rng.uniform(-30, 30, 2))) for _ in range(8)]
    T_cb = [invert(X) @ invert(T) @ T_base_board for T in true]
    read = list(true)
    # Station 1's reading is half a turn off: its motions fail the screening, and the board
    # it implies is nowhere near the others'.
    read[1] = true[1] @ homogeneous(matrix_from_rotvec(np.radians([0.0, 170.0, 0.0])),
                                    np.zeros(3))
    group = GroupPoses(0, tuple(read), tuple(T_cb), np.radians(0.05))
    result = solve_poses([group], "bm")
    assert np.degrees(rotation_error_rad(result.X[:3, :3], X[:3, :3])) < 1e-6
