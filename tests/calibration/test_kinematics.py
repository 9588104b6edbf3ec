"""The head's own parameters fitted with X (calibration/kinematics.py)."""

import numpy as np

from mmv.calibration.geometry import T_base_end_from_angles, rotation_error_rad
from mmv.calibration.kinematics import HEAD_PARAMETERS, NOMINAL_HEAD, fit_head, head_pose
from mmv.pipeline import joint_prior
from mmv.sim.synthetic import synthesize
from mmv.sim.world import SimConfig


def test_the_nominal_head_is_the_ideal_one():
    for pitch, yaw in ((0.1, -0.2), (-0.3, 0.25)):
        np.testing.assert_allclose(head_pose(NOMINAL_HEAD, [pitch, yaw]),
                                   T_base_end_from_angles(pitch, yaw), atol=1e-15)


def test_a_head_with_offset_and_skewed_axes_is_recovered_with_x():
    # 12 groups of corners at 0.05 px on a head whose pitch axis misses the yaw axis by 2 mm,
    # 0.3 deg off square, encoders 500 ppm off: the ideal model's X is off by several of its
    # sigma; fitting the head brings X within its own sigma's reach, and the head's
    # parameters within three of their sigma.
    config = SimConfig(groups=12, measure_triples=0, corner_noise_px=0.05, seed=5,
                       axis_offset_mm=2.0, axis_skew_deg=0.3, encoder_scale_ppm=500.0)
    synthetic = synthesize(config, corners=True)
    session = synthetic.session(workers=1)
    ref = session.solve("refine").refinement
    used = {(f.group, f.station) for f in ref.stations}
    stations = [s for s in session.stations if (s.group, s.station) in used]
    fit = fit_head(stations, session.camera, ref.X, ref.T_base_board,
                   joint_prior(session.dataset).angle_rad, ref.corner_sigma_px)
    X = synthetic.scene.X
    ideal_deg = np.degrees(rotation_error_rad(ref.X[:3, :3], X[:3, :3]))
    head_deg = np.degrees(rotation_error_rad(fit.X[:3, :3], X[:3, :3]))
    sigma_deg = np.degrees(np.linalg.norm(np.sqrt(np.diag(fit.covariance)[:3])))
    assert head_deg < ideal_deg / 2 and head_deg < 3 * sigma_deg
    truth = np.array([2.0, 0.3, 1.0005, 1.0005])
    assert np.all(np.abs(fit.head[:4] - truth) < 3 * fit.head_sigma[:4])
    assert {"axis_offset_mm", "axis_skew_deg"} <= set(fit.estimated)
    # Without a station's approach there is no backlash to fit: both are held, and why.
    held = dict(fit.held)
    assert "no approach recorded" in held["pitch_backlash_deg"]


def test_the_ideal_head_is_kept_when_the_head_parameters_do_not_earn_their_place():
    config = SimConfig(groups=6, measure_triples=0, corner_noise_px=0.05, seed=2)
    session = synthesize(config, corners=True).session(workers=1)
    ref = session.solve("refine").refinement
    choice = session.choose_head(ref)
    # Offset, skew, both scales and both backlashes (every station records its approach)
    # on an ideal head; a backlash fitted below zero (about half of them, on a head without
    # any) is held at 0 and leaves the test.
    held = dict(choice.head.held)
    below = [p for p in ("pitch_backlash_deg", "yaw_backlash_deg")
             if "below zero" in held.get(p, "")]
    assert choice.dof == 6 - len(below)
    assert not choice.head_chosen and choice.chosen is choice.ideal


def test_a_fitted_heads_chain_is_its_pose_and_its_jacobian_is_its_derivative():
    from mmv.calibration.geometry import rotvec_from_matrix
    from mmv.calibration.kinematics import IDEAL_HEAD, head_chain

    head = [1.5, 0.3, 1.0003, 0.9995, 0.05, 0.02]
    chain = head_chain(head)
    for readings, approach in (((10.0, -20.0), (1, 1)), ((-35.0, 12.5), (-1, 1)),
                               ((3.0, 44.0), (1, -1))):
        yaw, pitch = readings
        np.testing.assert_allclose(chain.T_base_end(readings, approach),
                                   head_pose(head, np.radians([pitch, yaw]), approach),
                                   atol=1e-12)
        np.testing.assert_allclose(IDEAL_HEAD.T_base_end(readings),
                                   T_base_end_from_angles(*np.radians([pitch, yaw])),
                                   atol=1e-15)
        # The reading Jacobian against central differences of the pose, per radian.
        J = chain.reading_jacobian(readings, approach)
        T0 = chain.T_base_end(readings, approach)
        h = 1e-6
        for i in range(2):
            up, down = list(readings), list(readings)
            up[i] += np.degrees(h)
            down[i] -= np.degrees(h)
            T1, T2 = chain.T_base_end(up, approach), chain.T_base_end(down, approach)
            rho = (rotvec_from_matrix(T1[:3, :3] @ T0[:3, :3].T) -
                   rotvec_from_matrix(T2[:3, :3] @ T0[:3, :3].T)) / (2 * h)
            np.testing.assert_allclose(J[:3, i], rho, atol=1e-7)
            np.testing.assert_allclose(J[3:, i], (T1[:3, 3] - T2[:3, 3]) / (2 * h), atol=1e-6)


def test_the_head_fits_covariance_is_its_bound_at_the_truth():
    from mmv.calibration.kinematics import head_crb

    config = SimConfig(groups=8, measure_triples=0, corner_noise_px=0.05, seed=3,
                       axis_offset_mm=2.0, axis_skew_deg=0.3, encoder_scale_ppm=500.0)
    synthetic = synthesize(config, corners=True)
    session = synthetic.session(workers=1)
    ref = session.solve("refine", keep_all=True).refinement
    choice = session.choose_head(ref)
    used = {(f.group, f.station) for f in ref.stations}
    stations = [s for s in session.stations if (s.group, s.station) in used]
    approach = [session.dataset.groups[s.group][s.station].approach for s in stations]
    truth = np.array([2.0, 0.3, 1.0005, 1.0005, 0.0, 0.0])
    fit = choice.head
    # The bound of the problem the fit solved: a backlash fitted below zero is held.
    solved = [p for p in HEAD_PARAMETERS if p in fit.free]
    bound = head_crb(stations, session.camera, synthetic.scene.X, synthetic.scene.T_base_board,
                     truth, joint_prior(session.dataset).angle_rad, 0.05, approach, solved)
    # Evaluated at the solution instead of the truth, and whitened by the noise the residuals
    # estimate rather than the true one, the fit's own covariance is the same within a few %.
    np.testing.assert_allclose(np.sqrt(np.diag(fit.covariance)),
                               np.sqrt(np.diag(bound.X_covariance)), rtol=0.05)
    np.testing.assert_allclose(fit.head_sigma, bound.head_sigma, rtol=0.05)
    # And the bound is a bound: the ideal head's sigma, with four fewer unknowns, is smaller.
    ideal = head_crb(stations, session.camera, synthetic.scene.X, synthetic.scene.T_base_board,
                     truth, joint_prior(session.dataset).angle_rad, 0.05, approach, estimate=())
    assert np.trace(ideal.X_covariance[3:, 3:]) < np.trace(bound.X_covariance[3:, 3:])


def _chain_stations(chain, readings_deg, approach, noise_px, seed):
    from mmv.sim.chains import chain_session

    s = chain_session(chain, chain, readings_deg, approach, noise_px, seed)
    return list(s.stations), s.camera, s.X, s.T_base_board


def test_a_chain_of_three_joints_is_fitted_with_its_gauges_held():
    # Yaw, pitch, then a roll about the optical axis, each a little off nominal: the fit
    # finds which of its 21 parameters the motions determine (the first joint's line and
    # every zero are gauges), recovers the others within their sigma, and X with them.
    from mmv.calibration.kinematics import Chain, Joint, fit_chain, identify, perturbed

    nominal = Chain((Joint("yaw", "yaw_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),
                     Joint("pitch", "pitch_deg", (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                     Joint("roll", "roll_deg", (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))))
    truth = {"pitch.point_v_mm": 1.5, "pitch.axis_v_deg": 0.4, "roll.axis_u_deg": -0.3,
             "roll.point_u_mm": 2.0, "roll.scale": 8e-4, "yaw.scale": -5e-4}
    true_chain = perturbed(nominal, truth)
    rng = np.random.default_rng(4)
    readings = rng.uniform([-25, -20, -40], [25, 20, 40], (40, 3))
    stations, camera, X, B = _chain_stations(true_chain, readings, None, 0.05, 5)
    free, held = identify(nominal, readings, None, X, B)
    # 3 x 7 parameters: backlash unrecorded (3); gauges (9): the yaw line (4), the pitch
    # line's shift along and turn about the yaw axis (2), and every zero (the outer ones a
    # turn of the base or end frame, the middle one what a turn of the roll axis gives).
    # What is left is 4 n - 6 of the lines (the known count for a revolute chain with free
    # base and tool frames) and the three scales.
    assert len(free) == 21 - 3 - 9 == 4 * 3 - 6 + 3
    reasons = dict(held)
    assert all("gauge" in reasons[f"yaw.{p}"] for p in ("axis_u_deg", "axis_v_deg",
                                                        "point_u_mm", "point_v_mm"))
    assert "no approach recorded" in reasons["roll.backlash_deg"]
    # Start from the nominal chain's fit (what a pose-based method and the nominal refine give).
    start = fit_chain(stations, readings, camera, nominal, X, B, np.radians(0.01), 0.05,
                      estimate=())
    fit = fit_chain(stations, readings, camera, nominal, start.X, start.T_base_board,
                    np.radians(0.01), 0.05)
    assert set(fit.free) == set(free)
    for name, value, sigma in zip(fit.free, fit.offsets, fit.sigma):
        assert abs(value - truth.get(name, 0.0)) < 4 * sigma, name
    err_mm = np.linalg.norm(fit.X[:3, 3] - X[:3, 3])
    sigma_mm = np.sqrt(np.trace(fit.covariance[3:, 3:]))
    assert err_mm < 4 * sigma_mm
    assert np.linalg.norm(start.X[:3, 3] - X[:3, 3]) > 3 * err_mm
    np.testing.assert_allclose(fit.corner_sigma_px, 0.05, rtol=0.15)


def test_a_joint_that_never_moves_is_not_determined_and_one_axis_leaves_x_open():
    import pytest

    from mmv.calibration.kinematics import IDEAL_HEAD, Chain, Joint, identify
    from mmv.errors import GeometryError

    rng = np.random.default_rng(1)
    readings = np.c_[rng.uniform(-30, 30, 20), np.full(20, 5.0)]  # pitch stays at 5 deg
    stations, camera, X, B = _chain_stations(IDEAL_HEAD, readings, None, 0.05, 2)
    with pytest.raises(GeometryError, match="undetermined"):
        identify(IDEAL_HEAD, readings, None, X, B)  # yaw alone: X's shift along it is open
    turntable = Chain((Joint("turn", "turn_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),))
    with pytest.raises(GeometryError, match="undetermined"):
        identify(turntable, readings[:, :1], None, X, B)
    # Both joints moving, but every station reached pitch from above: its backlash is a
    # constant offset, which X absorbs.
    readings[:, 1] = rng.uniform(-20, 20, 20)
    approach = np.c_[rng.choice([-1, 1], 20), np.ones(20, int)]
    free, held = identify(IDEAL_HEAD, readings, approach, X, B)
    assert "yaw.backlash_deg" in free and "pitch.backlash_deg" not in free
    assert "one side" in dict(held)["pitch.backlash_deg"]


def test_a_chains_poses_at_many_stations_are_its_poses_one_at_a_time():
    from mmv.calibration.kinematics import Chain, Joint

    chain = Chain((Joint("a", "a_deg", (0.1, 1.0, 0.05), (3.0, 0.0, -2.0), 1.001, 0.5, 0.2),
                   Joint("b", "b_deg", (1.0, 0.02, 0.0), (0.0, 1.0, 4.0), 0.999, -1.0, 0.1),
                   Joint("c", "c_deg", (0.0, 0.1, 1.0), (2.0, -1.0, 0.0))))
    rng = np.random.default_rng(0)
    readings = rng.uniform(-60, 60, (7, 3))
    approach = rng.choice([-1, 1], (7, 3))
    many = chain.T_base_end_many(readings, approach)
    for T, r, a in zip(many, readings, approach):
        np.testing.assert_allclose(T, chain.T_base_end(r, a), atol=1e-12)
    np.testing.assert_allclose(chain.T_base_end_many(readings)[2],
                               chain.T_base_end(readings[2]), atol=1e-12)


def test_a_chain_is_fitted_to_board_poses_alone():
    # The same three-joint chain seen only as PnP board poses (a dataset without corners):
    # the fit's residuals are the poses', their noise per component estimated; the chain's
    # parameters come out within their sigma, and X near its truth.
    from mmv.calibration.kinematics import Chain, Joint, choose_chain, perturbed
    from mmv.sim.chains import chain_session, pose_stations

    nominal = Chain((Joint("yaw", "yaw_deg", (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)),
                     Joint("pitch", "pitch_deg", (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))))
    truth = {"pitch.point_v_mm": 3.0, "pitch.axis_v_deg": 0.5, "pitch.scale": 1e-3}
    rng = np.random.default_rng(7)
    readings = rng.uniform(-25, 25, (60, 2))
    s = chain_session(perturbed(nominal, truth), nominal, readings, None, 0.05, 8)
    poses = pose_stations(s)
    choice = choose_chain(poses, readings, None, nominal, s.X, s.T_base_board,
                          np.radians(0.01), None)
    fit = choice.head
    assert choice.head_chosen and np.isnan(fit.corner_sigma_px)
    assert fit.pose_sigma is not None and fit.pose_sigma.shape == (6,)
    for name, value, sigma in zip(fit.names, fit.offsets, fit.sigma):
        assert abs(value - truth.get(name, 0.0)) < 4 * sigma, name
    err = np.abs(fit.X[:3, 3] - s.X[:3, 3])
    assert np.all(err < 4 * np.sqrt(np.diag(fit.covariance)[3:]) + 0.05), err
    assert np.linalg.norm(choice.ideal.X[:3, 3] - s.X[:3, 3]) > 2 * np.linalg.norm(err)


def test_pruning_holds_the_parameters_within_two_sigma_and_fits_the_rest_again():
    # A head whose only imperfection is its skew: pruned, the scales and the offset (within
    # two of their sigmas of nominal) are held with why, and the skew fitted again alone.
    from mmv.calibration.kinematics import IDEAL_HEAD, choose_chain, perturbed
    from mmv.sim.chains import chain_session

    rng = np.random.default_rng(3)
    readings = rng.uniform(-20, 20, (30, 2))
    s = chain_session(perturbed(IDEAL_HEAD, {"pitch.axis_v_deg": 0.4}), IDEAL_HEAD, readings,
                      None, 0.05, 4, count_deg=0.036)
    full = choose_chain(list(s.stations), readings, s.camera, IDEAL_HEAD, s.X, s.T_base_board,
                        np.radians(0.036 / np.sqrt(12)), 0.05)
    pruned = choose_chain(list(s.stations), readings, s.camera, IDEAL_HEAD, s.X,
                          s.T_base_board, np.radians(0.036 / np.sqrt(12)), 0.05, prune=True)
    z = {n: v / sd for n, v, sd in zip(full.head.free, full.head.offsets, full.head.sigma)}
    weak = {n for n, v in z.items() if abs(v) < 2}
    assert "axis_skew_deg" not in weak and weak  # the skew stands out, something does not
    assert set(pruned.head.free) == set(full.head.free) - weak
    held = dict(pruned.head.held)
    assert all("within 2 sigma of nominal" in held[n] for n in weak)
    assert pruned.head_chosen and pruned.dof == len(pruned.head.estimated)
