"""The joint MAP refinement (issue 5): exactness, optimality, covariance, outliers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mmv.calibration.board_pose import board_pose_from_corners
from mmv.calibration.crb import hand_eye_crb
from mmv.calibration.geometry import (
    T_base_end_from_angles,
    invert,
    matrix_from_rotvec,
    pitch_yaw_of,
    rot_x,
    rot_y,
    rotation_error_rad,
    rotvec_of,
)
from mmv.calibration.map_problem import MapProblem, map_cost
from mmv.calibration.refine import refine_hand_eye
from mmv.calibration.results import HandEyeResult
from mmv.calibration.screening import linear_start
from mmv.calibration.stations import CornerStation, JointPrior
from mmv.errors import GeometryError, InputError
from mmv.sim.synthetic import capture_protocol
from mmv.sim.world import Scene, SimConfig

from .conftest import ARM_CAMERA, arm_stations

PRIOR = JointPrior.from_platform(0.036)


def session(seed: int, noise_px: float, encoder_deg: float = 0.036, groups: int = 7,
            inner_corners=(6, 6), slip_deg: dict | None = None, blur_px: dict | None = None,
            hide: dict | None = None):
    """Scene, true end poses and CornerStations of one simulated session (corners drawn
    directly). ``slip_deg[(g, s)]`` adds to the true pitch behind the encoder's back,
    ``blur_px[(g, s)]`` replaces a station's corner noise, ``hide[(g, s)]`` keeps only the
    first n corners.
    """
    cfg = SimConfig(groups=groups, encoder_resolution_deg=encoder_deg, corner_noise_px=noise_px,
                    inner_corners=inner_corners, seed=seed, poses_only=True)
    rng = np.random.default_rng(seed)
    scene = Scene(cfg)
    protocol = capture_protocol(cfg, scene, rng)
    protocol_groups = [protocol.triple() for _ in range(cfg.groups)]
    stations, truth = [], []
    for gi, g in enumerate(protocol_groups):
        for si, st in enumerate(g):
            angles = np.radians(st.true_deg)
            angles[0] += np.radians((slip_deg or {}).get((gi, si), 0.0))
            T_true = T_base_end_from_angles(*angles)
            sigma = (blur_px or {}).get((gi, si), noise_px)
            q = scene.corners_px(T_true) + rng.normal(0, 1, (len(scene.corners_board), 2)) * sigma
            p = scene.corners_board
            n = (hide or {}).get((gi, si))
            if n is not None:
                q, p = q[:n], p[:n]
            T_cb = board_pose_from_corners(q, p, scene.camera).T_cam_board
            stations.append(CornerStation(gi, si, q, p, np.radians(st.encoder_deg), None, T_cb))
            truth.append(T_true)
    return scene, truth, stations


def test_noise_free_exact_readings_give_x_and_angles_exactly():
    scene, truth, stations = session(1, 0.0, encoder_deg=0.0)
    res = refine_hand_eye(stations, scene.camera, PRIOR)
    assert np.abs(res.X - scene.X).max() < 1e-9
    assert np.abs(res.T_base_board - scene.T_base_board).max() < 1e-6  # mm and unitless
    for fit, T in zip(res.stations, truth):
        assert np.abs(fit.T_base_end - T).max() < 1e-9
    assert res.rejections == ()
    assert res.start_method in ("bm", "lm", "park")


def test_noise_free_quantised_readings_fit_exactly_up_to_the_common_offset():
    # A common pitch offset is absorbed by X (Rot_x on its left) and a common yaw offset by
    # the board, so only the encoders' mean fixes them: the corrected angles are exact up to
    # one constant per joint, and the images are fitted exactly.
    scene, truth, stations = session(2, 0.0, encoder_deg=0.036)
    res = refine_hand_eye(stations, scene.camera, PRIOR)
    assert max(f.residual_rms_px for f in res.stations) < 1e-9
    d = np.array([f.angles_rad - pitch_yaw_of(T[:3, :3]) for f, T in zip(res.stations, truth)])
    assert np.ptp(d, axis=0).max() < 1e-9
    # Rot_y(yaw) Rot_x(pitch + c) X' = Rot_y(yaw) Rot_x(pitch) X  =>  X' = Rot_x(-c) X.
    assert np.abs(res.X[:3, :3] - rot_x(-d[0, 0]) @ scene.X[:3, :3]).max() < 1e-9


def test_cost_at_the_solution_is_below_the_cost_at_the_truth():
    scene, truth, stations = session(3, 0.1)
    res = refine_hand_eye(stations, scene.camera, PRIOR, screen=False, reject=False)
    problem = MapProblem(stations, scene.camera, PRIOR, scene.X, scene.T_base_board)
    at_truth = map_cost(problem, problem.z_from(scene.X, scene.T_base_board, truth),
                        res.corner_sigma_px)
    assert res.cost < at_truth
    assert res.corner_sigma_px == pytest.approx(0.1, rel=0.15)


def _check_jacobian(problem, z, J):
    """J against central differences of the residuals at z, and the sparsity covering it."""
    h = 1e-6
    J_fd = np.empty_like(J)
    for k in range(problem.n_params):
        e = np.zeros(problem.n_params)
        e[k] = h
        J_fd[:, k] = (problem.evaluate(z + e, 0.1, False)[0] -
                      problem.evaluate(z - e, 0.1, False)[0]) / (2 * h)
    assert np.abs(J - J_fd).max() < 1e-5 * np.abs(J).max()
    assert np.all(problem.sparsity() | (J == 0))


def test_analytic_jacobian_matches_finite_differences():
    scene, truth, stations = session(4, 0.1, groups=2)
    # One end_pose station, to cover the 6-DOF branch.
    stations[1] = dataclasses.replace(stations[1], encoder_rad=None,
                                      end_pose=stations[1].T_base_end)
    problem = MapProblem(stations, scene.camera, PRIOR, scene.X, scene.T_base_board)
    rng = np.random.default_rng(0)
    z = problem.z_start(scene.X, scene.T_base_board) + rng.normal(0, 1e-2, problem.n_params)
    _, J = problem.evaluate(z, 0.1)
    _check_jacobian(problem, z, J)


@pytest.mark.parametrize("inverted", [False, True])
def test_the_error_fields_jacobian_matches_finite_differences(inverted):
    """End-pose stations with the pose-correlated error field (and eye-to-hand's inverted
    readings): the field's columns and rows are differentiated right, and the sparsity says
    where they are."""
    from .conftest import ARM_X

    stations = [dataclasses.replace(s, inverted_reading=inverted)
                for s in arm_stations(8, 3, robot_noise=(0.02, 0.2))]
    prior = dataclasses.replace(_arm_prior(), field_rotation_rad=np.radians(0.03),
                                field_translation_mm=0.3)
    B = stations[0].T_base_end @ ARM_X @ stations[0].T_cam_board
    problem = MapProblem(stations, ARM_CAMERA, prior, ARM_X, B)
    assert problem.n_field == 18
    rng = np.random.default_rng(1)
    z = problem.z_start(ARM_X, B) + rng.normal(0, 1e-3, problem.n_params)
    r, J = problem.evaluate(z, 0.1)
    assert r.size == problem.n_corner_rows + 6 * 8 + 18
    _check_jacobian(problem, z, J)
    # The field moves the prior rows, not the corners.
    assert np.all(J[: problem.n_corner_rows, 12:30] == 0)
    assert np.abs(J[problem.n_corner_rows:, 12:30]).max() > 0


def test_the_stacked_end_poses_are_each_stations():
    """MapProblem.end_poses (all stations at once) against each station's pose from its own
    unknowns: paper eq. 4 for joint angles, ``Exp(rho) R_read, t_read + kappa`` for robots."""
    scene, truth, stations = session(4, 0.1, groups=2)
    stations[1] = dataclasses.replace(stations[1], encoder_rad=None,
                                      end_pose=stations[1].T_base_end)
    problem = MapProblem(stations, scene.camera, PRIOR, scene.X, scene.T_base_board)
    rng = np.random.default_rng(5)
    z = problem.z_start(scene.X, scene.T_base_board) + rng.normal(0, 0.1, problem.n_params)
    R, t = problem.end_poses(z)
    for i, st in enumerate(stations):
        c = problem.col0[i]
        if st.end_pose is not None:
            R_i = matrix_from_rotvec(z[c:c + 3]) @ st.end_pose[:3, :3]
            t_i = st.end_pose[:3, 3] + z[c + 3:c + 6]
        else:
            R_i, t_i = rot_y(z[c + 1]) @ rot_x(z[c]), np.zeros(3)
        np.testing.assert_allclose(R[i], R_i, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t[i], t_i, rtol=0, atol=1e-12)
    _, _, ends = problem.poses(z)
    np.testing.assert_allclose(np.array(ends)[:, :3, :3], R, rtol=0, atol=0)


def test_the_leverage_is_the_hat_matrix_diagonal():
    """_linearise's leverage (U's squared rows) is the hat matrix's diagonal."""
    from mmv.calibration.refine import _linearise

    scene, truth, stations = session(4, 0.1, groups=2)
    problem = MapProblem(stations, scene.camera, PRIOR, scene.X, scene.T_base_board)
    sol = _linearise(problem, problem.z_start(scene.X, scene.T_base_board), 0.1)
    # The hat matrix is Q Q^T of J = Q R, independently of the SVD.
    Q, _ = np.linalg.qr(sol.J)
    np.testing.assert_allclose(sol.leverage, np.sum(Q**2, axis=1), rtol=0, atol=1e-12)
    # The triple product through C, as it was computed before, loses C's conditioning
    # (J's squared, 1e10 here) to rounding: 2e-12 off.
    np.testing.assert_allclose(sol.leverage,
                               np.einsum("ij,jk,ik->i", sol.J, sol.covariance, sol.J),
                               rtol=0, atol=1e-10)
    np.testing.assert_allclose(sol.covariance @ (sol.J.T @ sol.J), np.eye(problem.n_params),
                               atol=1e-6)


def test_the_corner_sigma_from_the_normal_equations_is_the_svds():
    """_sigma_at's corner leverage (a trace through the normal equations) is the sum of the
    SVD's leverage over the corner rows, here where J^T J is conditioned 1e10."""
    from mmv.calibration.refine import _linearise, _sigma_at

    scene, truth, stations = session(4, 0.1, groups=2)
    problem = MapProblem(stations, scene.camera, PRIOR, scene.X, scene.T_base_board)
    z = problem.z_start(scene.X, scene.T_base_board)
    sol = _linearise(problem, z, 0.1)
    n = problem.n_corner_rows
    r_px = sol.r[:n] * 0.1
    expected = np.sqrt(r_px @ r_px / (n - sol.leverage[:n].sum()))
    assert _sigma_at(problem, z, 0.1) == pytest.approx(expected, rel=1e-12)


def test_the_corner_sigma_refuses_a_problem_that_is_not_determined():
    """Two unknowns the data cannot tell apart (equal columns of J), or all but (columns
    1e-13 apart): the SVD's GeometryError, not a noise level from a singular system."""
    from mmv.calibration.refine import _sigma_at
    from mmv.errors import GeometryError

    scene, truth, stations = session(4, 0.1, groups=2)
    problem = MapProblem(stations, scene.camera, PRIOR, scene.X, scene.T_base_board)
    evaluate = problem.evaluate

    for apart in (0.0, 1e-13):
        def twin_columns(z, sigma_px, jacobian=True, apart=apart):
            r, J = evaluate(z, sigma_px, jacobian)
            J = J.copy()
            J[:, 4] = J[:, 3] * (1 + apart)
            return r, J

        problem.evaluate = twin_columns
        with pytest.raises(GeometryError, match="not determined"):
            _sigma_at(problem, problem.z_start(scene.X, scene.T_base_board), 0.1)


def test_end_pose_stations_noise_free_exact():
    scene, truth, stations = session(5, 0.0, encoder_deg=0.0, groups=4)
    stations = [dataclasses.replace(s, encoder_rad=None, end_pose=s.T_base_end)
                for s in stations]
    prior = JointPrior.from_platform(None, rotation_precision_deg=0.05)
    res = refine_hand_eye(stations, scene.camera, prior)
    assert np.abs(res.X - scene.X).max() < 1e-9


def test_covariance_matches_the_monte_carlo_spread():
    # 40 sessions of a small problem (3 groups, 5x4 corners), each with fresh start poses,
    # encoder quantisation and corner noise. The normalised error e^T C^-1 e has mean 6 if C
    # is right; over 40 trials its sample mean has a standard deviation of about 0.55, so
    # [4.2, 7.8] (+-30%) is a tolerance of more than 3 standard deviations.
    nees, rot, rot_pred = [], [], []
    for trial in range(40):
        scene, _, stations = session(1000 + trial, 0.2, groups=3, inner_corners=(5, 4))
        res = refine_hand_eye(stations, scene.camera, PRIOR, screen=False, reject=False)
        e = np.concatenate([rotvec_of(scene.X[:3, :3] @ res.X[:3, :3].T),
                            scene.X[:3, 3] - res.X[:3, 3]])
        nees.append(e @ np.linalg.solve(res.covariance, e))
        rot.append(rotation_error_rad(res.X[:3, :3], scene.X[:3, :3]) ** 2)
        rot_pred.append(np.trace(res.covariance[:3, :3]))
    assert 4.2 < np.mean(nees) < 7.8
    assert 0.7 < np.sqrt(np.mean(rot) / np.mean(rot_pred)) < 1.3


def test_crb_agrees_with_the_covariance_at_the_estimate():
    scene, truth, stations = session(6, 0.1)
    bound = hand_eye_crb(stations, scene.camera, PRIOR, scene.X, scene.T_base_board, truth, 0.1)
    res = refine_hand_eye(stations, scene.camera, PRIOR)
    # The bound and the refinement's own covariance describe the same information, at the
    # truth and at the estimate: they agree to well within a factor 1.5 (rms, degrees).
    predicted = np.degrees(np.sqrt(np.trace(res.covariance[:3, :3])))
    assert 0.67 < predicted / bound.rotation_rms_deg < 1.5
    assert np.all(np.linalg.eigvalsh(bound.covariance) > 0)


def test_slip_between_encoder_and_camera_is_rejected_and_named():
    slip = {(2, 1): 0.3, (2, 2): 0.3}
    scene, _, stations = session(7, 0.1, slip_deg=slip)
    res = refine_hand_eye(stations, scene.camera, PRIOR)
    named = {(r.group, r.station) for r in res.rejections if r.station is not None}
    grouped = {r.group for r in res.rejections if r.station is None}
    assert set(slip) <= named or 2 in grouped
    assert all("slip" in r.reason for r in res.rejections if r.station is not None)
    assert np.degrees(rotation_error_rad(res.X[:3, :3], scene.X[:3, :3])) < 0.15


def test_blurred_station_is_rejected_and_named():
    scene, _, stations = session(8, 0.1, blur_px={(3, 1): 1.5})
    res = refine_hand_eye(stations, scene.camera, PRIOR, screen=False)
    assert [(r.group, r.station) for r in res.rejections] == [(3, 1)]
    assert "blurred" in res.rejections[0].reason
    assert res.corner_sigma_px == pytest.approx(0.1, rel=0.15)


def test_partly_hidden_board_is_data_not_an_outlier():
    scene, _, stations = session(9, 0.1, hide={(1, 0): 15, (4, 2): 20})
    res = refine_hand_eye(stations, scene.camera, PRIOR)
    assert res.rejections == ()
    assert len(res.stations) == len(stations)


def test_screening_rejects_a_gross_slip_group_before_refining():
    scene, _, stations = session(10, 0.1, slip_deg={(5, 1): 3.0, (5, 2): 3.0})
    res = refine_hand_eye(stations, scene.camera, PRIOR, reject=False)
    assert [(r.group, r.station, r.stage) for r in res.rejections] == [(5, None, "screening")]
    assert "theta_B - theta_A" in res.rejections[0].reason


def test_input_errors():
    with pytest.raises(InputError, match="exactly one of encoder_rad and end_pose"):
        CornerStation(0, 0, np.zeros((4, 2)), np.zeros((4, 3)), None, None, np.eye(4))
    with pytest.raises(InputError, match="same number"):
        CornerStation(0, 0, np.zeros((4, 2)), np.zeros((5, 3)), np.zeros(2), None, np.eye(4))
    with pytest.raises(InputError, match="encoder_resolution_deg"):
        JointPrior.from_platform(None)


# Inputs that make the refinement fail (issue 9, item 4): a GeometryError naming refine (or
# the linear start it depends on), never a traceback nor a reflection handed on.

def _replace_station(stations, i, **fields):
    return [dataclasses.replace(s, **fields) if k == i else s for k, s in enumerate(stations)]


@pytest.fixture(scope="module")
def small_session():
    return session(3, 0.05, groups=3)


def test_refine_on_identical_stations_is_a_clear_error(small_session):
    scene, _, stations = small_session
    same = [dataclasses.replace(stations[0], group=i // 3, station=i % 3) for i in range(9)]
    with pytest.raises(GeometryError, match=r"refine has no solution: the end does not turn"):
        refine_hand_eye(same, scene.camera, PRIOR)


@pytest.mark.parametrize("field,bad,match", [
    ("T_cam_board", lambda s: s.T_cam_board @ np.diag([-1.0, 1, 1, 1]),
     r"refine: group 1 station 1 T_cam_board is a reflection \(det -1\)"),
    ("T_cam_board", lambda s: s.T_cam_board * np.nan,
     r"refine: group 1 station 1 T_cam_board is not finite"),
    ("encoder_rad", lambda s: s.encoder_rad * np.nan,
     r"refine: group 1 station 1 T_base_end is not finite"),
    ("q_px", lambda s: s.q_px * np.nan,
     r"refine: group 1 station 1: the corners q_px are not finite"),
])
def test_refine_refuses_unusable_stations(small_session, field, bad, match):
    scene, _, stations = small_session
    broken = _replace_station(stations, 4, **{field: bad(stations[4])})
    with pytest.raises(GeometryError, match=match):
        refine_hand_eye(broken, scene.camera, PRIOR)


def test_refine_refuses_a_reflected_start(small_session):
    scene, _, stations = small_session
    start = HandEyeResult("park", scene.X @ np.diag([-1.0, 1, 1, 1]), (0,), ())
    with pytest.raises(GeometryError, match=r"park returned a reflection \(det -1\)"):
        refine_hand_eye(stations, scene.camera, PRIOR, start=start)


def test_a_failed_park_start_says_why_refine_used_it(small_session):
    """One group of tiny motions: bm and lm have too few groups, so refine starts from park,
    which returns a non-rotation; the message says where park came from."""
    scene, _, stations = small_session
    angles = [(0, 0), (0.01, 0), (0.01, 0.01)]
    tiny = [dataclasses.replace(stations[k], encoder_rad=np.radians(a),
                                T_cam_board=invert(scene.X)
                                @ invert(T_base_end_from_angles(*np.radians(a)))
                                @ scene.T_base_board)
            for k, a in enumerate(angles)]
    with pytest.raises(GeometryError, match=r"park returned a matrix that is not a rotation.*"
                                            r"give more groups \(refine starts from park when "
                                            r"bm and lm find too few complete ones\)"):
        linear_start(tiny, np.radians(0.036))


def _arm_prior():
    return JointPrior.from_platform(None, rotation_precision_deg=0.02,
                                    translation_precision_mm=0.1)


def test_one_wrong_robot_reading_in_fifteen_is_rejected_and_named():
    """In ten stations the fitted translation noise takes one reading 3 mm off up to 0.44 mm,
    noisy data or not (as three in ten below make a noisier robot), and the reading is then
    within the rejection's 5 sigma: on noise-free data it was rejected in ten only while the
    level search stopped at its start (0.1 mm)."""
    stations = arm_stations(15, 5, bad=4, bad_mm=3.0)
    res = refine_hand_eye(stations, ARM_CAMERA, _arm_prior())
    assert [(r.group, r.station) for r in res.rejections] == [(0, 4)]
    assert "end pose moved" in res.rejections[0].reason


def test_rejection_stops_when_more_than_a_fifth_would_go():
    """Five slipped stations of 21: the noise model, not the data, is wrong; say so."""
    slip = {(g, 1): 0.3 for g in range(5)}
    scene, _, stations = session(7, 0.1, slip_deg=slip)
    with pytest.raises(GeometryError, match=r"more than 20% of the 21 stations stand out") as e:
        refine_hand_eye(stations, scene.camera, PRIOR, screen=False)
    message = str(e.value)
    assert "already: group" in message and "slip" in message
    assert sum(f"g{g}s1 " in message or f"group {g} station 1:" in message
               for g in range(5)) == 5
    assert "Check the encoders for slips" in message


def test_wrong_robot_readings_beyond_a_fifth_widen_the_fitted_noise_instead():
    """On end-pose data the robot's noise is fitted: three readings in ten 3 mm off make a
    noisier robot, not three outliers, and X's sigma says so."""
    stations = arm_stations(10, 5, bad=(1, 4, 7), bad_mm=3.0, robot_noise=(0.02, 0.1),
                            corner_noise_px=0.05)
    res = refine_hand_eye(stations, ARM_CAMERA, _arm_prior())
    assert res.rejections == () and res.robot_noise.translation_mm > 0.5
    from .conftest import ARM_X

    error = np.linalg.norm(res.X[:3, 3] - ARM_X[:3, 3])
    assert error < 3 * np.linalg.norm(res.sigma_translation_mm)


def test_noise_free_end_pose_data_gives_X_exactly():
    from .conftest import ARM_X

    res = refine_hand_eye(arm_stations(10, 7), ARM_CAMERA, _arm_prior())
    assert np.degrees(rotation_error_rad(res.X[:3, :3], ARM_X[:3, :3])) < 1e-9
    assert np.linalg.norm(res.X[:3, 3] - ARM_X[:3, 3]) < 1e-9


@pytest.mark.parametrize("rot_deg,trans_mm", [(0.02, 0.2), (0.05, 0.1)])
def test_the_robot_noise_estimate_converges_to_the_simulated_one(rot_deg, trans_mm):
    """Started 3x off (the user's figure is a start, not the truth), over 40 stations.

    The figure keeps a weak pull (VCE_PRIOR_ROWS rows against about 60 of the images')."""
    stations = arm_stations(40, 9, robot_noise=(rot_deg, trans_mm), corner_noise_px=0.05)
    start = JointPrior.from_platform(None, rotation_precision_deg=3 * rot_deg,
                                     translation_precision_mm=trans_mm / 3)
    noise = refine_hand_eye(stations, ARM_CAMERA, start).robot_noise
    assert noise.rotation_deg == pytest.approx(rot_deg, rel=0.15)
    assert noise.translation_mm == pytest.approx(trans_mm, rel=0.15)
    assert 0 < noise.rotation_spread_deg < 0.25 * noise.rotation_deg
    assert (noise.start_rotation_deg, noise.start_translation_mm) == pytest.approx(
        (3 * rot_deg, trans_mm / 3))


def _scaled_views(seed: int, scale: float):
    """A session whose every view is scaled about its corners' centre by one random factor
    of std ``scale`` (as a focus that breathes): an error shared within a view, which the
    noise model (independent corners) does not have and a station's angles cannot absorb."""
    scene, truth, stations = session(seed, 0.05, groups=5)
    rng = np.random.default_rng([seed, 5])
    out = []
    for s in stations:
        c = s.q_px.mean(axis=0)
        out.append(dataclasses.replace(s, q_px=c + (s.q_px - c) *
                                       (1.0 + scale * rng.standard_normal())))
    return scene, out


def test_the_model_covariance_stands_when_the_model_explains_the_stations():
    scene, _, stations = session(21, 0.1, groups=5)
    res = refine_hand_eye(stations, scene.camera, PRIOR, screen=False, reject=False)
    assert res.inflation == 1.0
    np.testing.assert_array_equal(res.covariance, res.model_covariance)


def test_errors_shared_within_a_view_widen_the_covariance_to_the_actual_error():
    """Each view scaled by a 0.2% error of its own: the model's covariance (independent
    corners) is far too small; the stations' jackknife widens it to the error's size."""
    errors, model, reported = [], [], []
    for trial in range(8):
        scene, stations = _scaled_views(300 + trial, 0.002)
        res = refine_hand_eye(stations, scene.camera, PRIOR, screen=False, reject=False)
        assert res.inflation > 1.0
        errors.append(np.sum((res.X[:3, 3] - scene.X[:3, 3]) ** 2))
        model.append(np.trace(res.model_covariance[3:, 3:]))
        reported.append(np.trace(res.covariance[3:, 3:]))
    actual = np.sqrt(np.mean(errors))
    assert np.sqrt(np.mean(model)) < 0.5 * actual
    assert 0.6 < np.sqrt(np.mean(reported)) / actual < 1.6


def _field_off(monkeypatch):
    import mmv.calibration.refine as refine

    monkeypatch.setattr(refine, "FIELD_MIN_STATIONS", 10**6)


def test_a_pose_correlated_robot_error_is_taken_up_by_the_field(monkeypatch):
    """A robot error linear in the flange's position (as a miscalibrated arm's) beside small
    independent noise, over four sessions: the field model keeps X where the independent
    model, which reads the error as noise, lets it pull X off, and its sigma says how far."""
    from .conftest import ARM_X

    def errors(r):
        return (np.degrees(rotation_error_rad(r.X[:3, :3], ARM_X[:3, :3])),
                np.linalg.norm(r.X[:3, 3] - ARM_X[:3, 3]))

    sessions = [arm_stations(24, seed, robot_noise=(0.005, 0.03), corner_noise_px=0.05,
                             field=(0.03, 0.3)) for seed in (10, 11, 12, 13)]
    field = [refine_hand_eye(s, ARM_CAMERA, _arm_prior()) for s in sessions]
    _field_off(monkeypatch)
    iid = [refine_hand_eye(s, ARM_CAMERA, _arm_prior()) for s in sessions]
    assert all(r.robot_noise.field_rotation_deg is None for r in iid)
    assert all(r.robot_noise.field_rotation_deg > 0.005 for r in field)

    def rms(results):
        return np.sqrt(np.mean(np.square([errors(r) for r in results]), axis=0))

    (rot, trans), (rot_iid, trans_iid) = rms(field), rms(iid)
    assert rot < 0.5 * rot_iid and trans < 0.8 * trans_iid
    for r in field:
        rot_i, trans_i = errors(r)
        assert rot_i < 3 * np.linalg.norm(r.sigma_rotation_deg)
        assert trans_i < 3 * np.linalg.norm(r.sigma_translation_mm)


def test_without_a_pose_correlated_error_the_field_costs_nothing(monkeypatch):
    """Independent robot noise only, four sessions of 12 stations: the field's levels stay
    below the independent noise's (the one prior row at the robot's figures keeps them off
    zero), and X is about as good as the independent model's."""
    from .conftest import ARM_X

    sessions = [arm_stations(12, seed, robot_noise=(0.02, 0.2), corner_noise_px=0.05)
                for seed in (20, 21, 22, 23)]
    field = [refine_hand_eye(s, ARM_CAMERA, _arm_prior()) for s in sessions]
    _field_off(monkeypatch)
    iid = [refine_hand_eye(s, ARM_CAMERA, _arm_prior()) for s in sessions]
    for r in field:
        n = r.robot_noise
        assert n.field_rotation_deg < n.rotation_deg
        assert n.field_translation_mm < n.translation_mm

    def rms(results):
        return np.sqrt(np.mean(np.square([
            (rotation_error_rad(r.X[:3, :3], ARM_X[:3, :3]),
             np.linalg.norm(r.X[:3, 3] - ARM_X[:3, 3])) for r in results]), axis=0))

    assert np.all(rms(field) < 1.25 * rms(iid))


def test_the_level_search_leaves_its_start_where_the_posterior_rises(monkeypatch):
    """On this session (one BLAS thread, as the tests run) L-BFGS-B's first step from the
    starting figures went to a corner of its bounds, failed there and stopped at the start:
    the levels came out as the user's figures and X's translation 8 sigma off. The search
    must end at a higher posterior than its start, as high as a search per row reaches."""
    import mmv.calibration.refine as refine
    from mmv.calibration import noise_levels

    calls = []
    search = refine.estimate_levels

    def recorded(rows, current, figures, free, floor_px, prior_rows, *args):
        found = search(rows, current, figures, free, floor_px, prior_rows, *args)
        calls.append((rows, np.asarray(current), figures, free, prior_rows, found))
        return found

    monkeypatch.setattr(refine, "estimate_levels", recorded)
    stations = arm_stations(24, 11, robot_noise=(0.005, 0.03), corner_noise_px=0.05,
                            field=(0.03, 0.3))
    refine_hand_eye(stations, ARM_CAMERA, _arm_prior(), reject=False)
    rows, start, figures, free, prior_rows, found = calls[0]

    def posterior(levels):
        return (noise_levels.restricted_log_likelihood(rows, levels)[0]
                + noise_levels._log_hyperprior(np.log(levels), figures, prior_rows))

    assert posterior(found) > posterior(start) + 100
    # Nothing higher nearby: a step of 2% on any level lowers it.
    for k in np.flatnonzero(free):
        for f in (0.98, 1.02):
            moved = found.copy()
            moved[k] *= f
            assert posterior(moved) <= posterior(found) + 1e-6
