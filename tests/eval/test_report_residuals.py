"""The report's residual geometry: exact on noise-free sessions, honest about what it counts."""

import numpy as np

from mmv.eval.report_residuals import (
    COVERAGE_CELLS,
    board_geometry,
    board_pose_in_base,
    coverage,
    station_residuals,
)
from mmv.sim.synthetic import synthesize
from mmv.sim.world import SimConfig

# Noise-free corners and encoders: PnP converges to about 1e-9 mm, the prediction with it.
EXACT_MM = 1e-6
EXACT_PX = 1e-6
SHIFTED_X_MIN_PX = 0.2


def _exact_session(distance_mm=600.0):
    config = SimConfig(groups=3, distance_mm=distance_mm, square_mm=30.0,
                       inner_corners=(6, 6), measure_triples=0, poses_only=True,
                       corner_noise_px=0.0, encoder_resolution_deg=0.0, motion_error_deg=0.0,
                       seed=4)
    synthetic = synthesize(config, corners=True)
    session = synthetic.session()
    return synthetic.scene, session.observations, session.dataset


def test_the_true_x_predicts_every_corner_exactly():
    scene, observations, dataset = _exact_session()
    T_base_board = board_pose_in_base(observations, scene.X)
    assert np.abs(T_base_board - scene.T_base_board).max() < EXACT_MM
    residuals = station_residuals(observations, scene.X, T_base_board, scene.camera,
                                  dataset.board.corners_mm())
    assert len(residuals) == sum(len(g) for g in observations)
    assert all(r.detected for r in residuals)
    assert max(r.rms_px for r in residuals) < EXACT_PX


def test_a_wrong_x_shows_in_the_residuals():
    scene, observations, dataset = _exact_session()
    X = scene.X.copy()
    X[0, 3] += 5.0  # mm
    residuals = station_residuals(observations, X, board_pose_in_base(observations, X),
                                  scene.camera, dataset.board.corners_mm())
    # The platform turns 10 deg between stations, so the averaged board pose cannot absorb a
    # shifted camera centre: 5 mm at 0.6 m moves the worst station's corners by about 0.35 px.
    assert max(r.rms_px for r in residuals) > SHIFTED_X_MIN_PX


def test_board_geometry_gives_the_simulated_distance():
    scene, observations, dataset = _exact_session(distance_mm=800.0)
    distance_mm, fill = board_geometry(observations, dataset, scene.camera)
    # The simulator places the board centre at distance_mm at the home pose; the other
    # stations turn about the module centre, close to the camera.
    assert abs(distance_mm - 800.0) < 50.0
    assert 0.0 < fill < 1.0


def test_coverage_counts_every_corner_once():
    scene, observations, dataset = _exact_session()
    residuals = station_residuals(observations, scene.X,
                                  board_pose_in_base(observations, scene.X), scene.camera,
                                  dataset.board.corners_mm())
    counts = coverage(residuals, scene.camera.image_size)
    assert counts.shape == (COVERAGE_CELLS[1], COVERAGE_CELLS[0])
    assert counts.sum() == sum(len(r.q_px) for r in residuals)
