"""The head's own parameters fitted with X (calibration/kinematics.py)."""

import numpy as np

from mmv.calibration.geometry import T_base_end_from_angles, rotation_error_rad
from mmv.calibration.kinematics import NOMINAL_HEAD, fit_head, head_pose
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
    # on an ideal head.
    assert choice.dof == 6 and not choice.head_chosen and choice.chosen is choice.ideal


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
    bound = head_crb(stations, session.camera, synthetic.scene.X, synthetic.scene.T_base_board,
                     truth, joint_prior(session.dataset).angle_rad, 0.05, approach)
    # Evaluated at the solution instead of the truth, and whitened by the noise the residuals
    # estimate rather than the true one, the fit's own covariance is the same within a few %.
    fit = choice.head
    np.testing.assert_allclose(np.sqrt(np.diag(fit.covariance)),
                               np.sqrt(np.diag(bound.X_covariance)), rtol=0.05)
    np.testing.assert_allclose(fit.head_sigma, bound.head_sigma, rtol=0.05)
    # And the bound is a bound: the ideal head's sigma, with four fewer unknowns, is smaller.
    ideal = head_crb(stations, session.camera, synthetic.scene.X, synthetic.scene.T_base_board,
                     truth, joint_prior(session.dataset).angle_rad, 0.05, approach, estimate=())
    assert np.trace(ideal.X_covariance[3:, 3:]) < np.trace(bound.X_covariance[3:, 3:])
