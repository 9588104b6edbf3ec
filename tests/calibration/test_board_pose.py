import numpy as np
import pytest

from mmv.calibration.board_pose import board_pose_from_corners, board_pose_in_other_order
from mmv.calibration.boards import Board
from mmv.calibration.corners import detect_corners
from mmv.calibration.geometry import T_base_end_from_angles, rotation_error_rad
from mmv.sim.world import Scene, SimConfig


@pytest.mark.parametrize("size,n_orders", [((6, 6), 4), ((8, 6), 2)])
def test_a_symmetric_boards_other_orders_are_its_pnp_turned(size, n_orders):
    # Checked against PnP solved from scratch in each order.
    scene = Scene(SimConfig(inner_corners=size, image_noise=2.0, seed=3))
    board = Board(size, scene.config.square_mm)
    rng = np.random.default_rng(4)
    for pitch, yaw in [(0.0, 0.0), (10.0, -10.0)]:
        d = detect_corners(scene.render(T_base_end_from_angles(np.radians(pitch),
                                                               np.radians(yaw)), rng), board)
        assert d.found and len(d.alternatives) == n_orders - 1
        p0 = board.corners_mm(d.ids)
        first = board_pose_from_corners(d.q_px, p0, scene.camera)
        for ids in d.alternatives:
            direct = board_pose_from_corners(d.q_px, board.corners_mm(ids), scene.camera)
            turned = board_pose_in_other_order(first, p0, board.corners_mm(ids))
            # PnP's own convergence, not the turn, sets the tolerance.
            assert np.degrees(rotation_error_rad(turned.T_cam_board[:3, :3],
                                                 direct.T_cam_board[:3, :3])) < 1e-4
            np.testing.assert_allclose(turned.T_cam_board[:3, 3], direct.T_cam_board[:3, 3],
                                       atol=1e-4)
            assert turned.rms_px == pytest.approx(direct.rms_px, abs=1e-4)


def test_an_order_that_is_no_symmetry_is_refused():
    board = Board((7, 6), 30.0)
    first = board_pose_from_corners(np.random.default_rng(0).uniform(0, 500, (42, 2)),
                                    board.corners_mm(), Scene(SimConfig()).camera)
    shuffled = board.corners_mm(np.random.default_rng(1).permutation(42))
    with pytest.raises(ValueError, match="not a symmetry"):
        board_pose_in_other_order(first, board.corners_mm(), shuffled)


def test_noise_free_views_come_out_exact():
    # OpenCV's Levenberg-Marquardt alone left 5 of these 630 views 2e-9 to 2e-8 mm off (and
    # one 8e-6 mm off under another BLAS kernel): it stops while still damped. The polish that
    # follows it brings each to the round-off floor.
    from mmv.sim.synthetic import synthesize

    worst_mm = 0.0
    for seed in range(30):
        config = SimConfig(groups=7, alpha_deg=10.0, beta_deg=10.0, distance_mm=600.0,
                           square_mm=30.0, inner_corners=(6, 6), measure_triples=0,
                           poses_only=True, corner_noise_px=0.0, encoder_resolution_deg=0.0,
                           motion_error_deg=0.0, seed=seed)
        session = synthesize(config, corners=True)
        for stations, views in zip(session.dataset.groups, session.groups):
            for station, view in zip(stations, views):
                worst_mm = max(worst_mm, float(np.abs(
                    station.board_pose[:3, 3] - view.T_cam_board_true[:3, 3]).max()))
    assert worst_mm < 1e-9
