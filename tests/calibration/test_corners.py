import cv2
import numpy as np
import pytest

from mmv.calibration.boards import Board, opencv_charuco_board
from mmv.calibration.camera import project_from
from mmv.calibration.corners import (
    check_pattern,
    detect_corners,
    detect_predicted,
    grid_symmetries,
    orient_chessboard,
    square_levels,
    to_grey,
)
from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, matrix_from_rotvec
from mmv.errors import InputError
from mmv.sim.world import Scene, SimConfig

# A corner of a clean render lies this close to its true projection (SB detector).
CORNER_TOLERANCE_PX = 0.3
SMALL = dict(image_size=(480, 384), K=((380.0, 0.0, 239.5), (0.0, 380.0, 191.5), (0, 0, 1)),
             dist=(-0.2, 0.08, 0.0, 0.0, 0.0), square_mm=20.0, image_noise=1.0, blur_px=0.6)


def test_square_grids_have_eight_symmetries_and_others_four():
    assert len(grid_symmetries((6, 6))) == 8
    assert len(grid_symmetries((7, 6))) == 4


def _posed(board, roll_deg, tilt_deg, distance_mm=520.0):
    """T_cam_board of a board facing the camera, rolled about its normal and tilted."""
    centre = board.corners_mm().mean(axis=0)
    R = matrix_from_rotvec(np.radians(tilt_deg)) @ matrix_from_rotvec(
        [0.0, 0.0, np.radians(roll_deg)])
    return homogeneous(R, np.array([0.0, 0.0, distance_mm]) - R @ centre)


def _ids_q(d):
    """Every id assignment the detection allows, as (N, 2) corners in id order."""
    out = []
    for ids in (d.ids,) + d.alternatives:
        q = np.empty_like(d.q_px)
        q[ids] = d.q_px
        out.append(q)
    return out


@pytest.mark.parametrize("size,n_orders", [((9, 6), 1), ((7, 6), 1), ((8, 6), 2), ((6, 6), 4)])
def test_every_roll_gives_physical_ids(size, n_orders):
    """Corner i is board point i at any roll: exactly for 9x6 and 7x6; for the symmetric
    8x6 and 6x6 the truth is one of the orders the pattern allows, left to the motions."""
    scene = Scene(SimConfig(inner_corners=size, **SMALL))
    board = Board(size, SMALL["square_mm"])
    rng = np.random.default_rng(sum(size))
    for roll in range(7, 367, 30):
        T = _posed(board, roll, [rng.uniform(-25, 25), rng.uniform(-25, 25), 0.0])
        d = detect_corners(scene.render_pose(T, rng), board)
        assert d.found, (roll, d.reason)
        truth = project_from(T, board.corners_mm(), scene.camera)
        errors = [np.abs(q - truth).max() for q in _ids_q(d)]
        assert len(errors) == n_orders
        if n_orders == 1:
            assert errors[0] < CORNER_TOLERANCE_PX, roll
        else:
            assert min(errors) < CORNER_TOLERANCE_PX, roll
            # The other orders are the board turned by its symmetry, far from the truth.
            square_px = SMALL["square_mm"] / 520 * 380
            assert sorted(errors)[1] > 2 * square_px, roll


@pytest.fixture(scope="module")
def rolled_7x6():
    scene = Scene(SimConfig(inner_corners=(7, 6), **SMALL))
    board = Board((7, 6), SMALL["square_mm"])
    T = _posed(board, 133.0, [12.0, -9.0, 0.0])
    image = scene.render_pose(T, np.random.default_rng(1))
    return image, project_from(T, board.corners_mm(), scene.camera), board


def test_order_does_not_depend_on_where_opencv_starts(rolled_7x6):
    image, truth, board = rolled_7x6
    for perm in grid_symmetries(board.inner_corners):
        problem, q, alternatives = orient_chessboard(image, truth[perm], board.inner_corners)
        assert problem == "" and alternatives == ()
        np.testing.assert_allclose(q, truth, atol=1e-12)


def test_a_grid_shifted_onto_the_board_edge_is_refused(rolled_7x6):
    image, truth, board = rolled_7x6
    cols, rows = board.inner_corners
    g = truth.reshape(rows, cols, 2)
    # One corner row beyond the first (the board's edge counted as a row), the last dropped.
    shifted = np.concatenate([2 * g[:1] - g[1:2], g[:-1]]).reshape(-1, 2)
    problem, q, _ = orient_chessboard(image, shifted, board.inner_corners)
    assert q is None and "shifted" in problem


def test_a_plain_image_has_no_pattern(rolled_7x6):
    _, truth, board = rolled_7x6
    flat = np.full((384, 480), 128, np.uint8)
    levels = square_levels(flat, truth.reshape(6, 7, 2))
    problem, dark = check_pattern(levels)
    assert dark is None and "do not alternate" in problem


def test_detection_rejects_what_fails_its_checks_and_says_why(rolled_7x6):
    image, _, _ = rolled_7x6
    d = detect_corners(image, Board((8, 6), SMALL["square_mm"]))
    assert not d.found and "8x6" in d.reason


@pytest.fixture(scope="module")
def scene():
    return Scene(SimConfig(inner_corners=(6, 6), image_noise=2.0, seed=0))


@pytest.mark.parametrize("detector,bound_px", [("sb", 0.15), ("classic", 0.3),
                                               ("saddle", 0.15)])
def test_detection_on_rendered_images_is_subpixel(scene, detector, bound_px):
    rng = np.random.default_rng(5)
    for pitch, yaw in [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (-8.0, 6.0)]:
        T = T_base_end_from_angles(np.radians(pitch), np.radians(yaw))
        d = detect_corners(scene.render(T, rng), (6, 6), detector)
        assert d.found, d.reason
        # Each search stands on its own: the saddle fit needs no fallback on these views.
        assert d.detector == {"sb": "sb-window"}.get(detector, detector)
        truth = scene.corners_px(T)
        err = min(np.linalg.norm(q - truth, axis=1).max() for q in _ids_q(d))
        assert err < bound_px


def test_board_not_found_is_a_result(scene):
    image = scene.render(np.eye(4), np.random.default_rng(0))
    d = detect_corners(image, (7, 5))
    assert not d.found and d.q_px is None and "7x5" in d.reason


def test_unknown_detector():
    with pytest.raises(InputError, match="unknown corner detector"):
        detect_corners(np.zeros((10, 10), np.uint8), (6, 6), "magic")


def test_grey_bgr_and_bgra_give_the_same_corners(rolled_7x6):
    image, _, board = rolled_7x6
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    bgra = cv2.cvtColor(image, cv2.COLOR_GRAY2BGRA)
    ref = detect_corners(image, board)
    for other in (bgr, bgra):
        d = detect_corners(other, board)
        np.testing.assert_allclose(d.q_px, ref.q_px, atol=1e-9)
    with pytest.raises(InputError, match="grey, BGR or BGRA"):
        to_grey(np.zeros((4, 4, 2), np.uint8))


def _charuco_view(board, hide_right_half=False):
    """A ChArUco board warped into a 640x480 view, and each corner id's true pixel."""
    px_per_mm = 4.0
    sx, sy = board.squares
    flat = opencv_charuco_board(board).generateImage(
        (int(sx * board.square_mm * px_per_mm), int(sy * board.square_mm * px_per_mm)))
    h, w = flat.shape
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]]) - 0.5
    dst = np.float32([[150, 60], [520, 100], [480, 420], [110, 380]])
    H = cv2.getPerspectiveTransform(src, dst)
    view = cv2.warpPerspective(flat, H, (640, 480), flags=cv2.INTER_AREA, borderValue=255)
    if hide_right_half:
        view[:, 330:] = 200
    p = board.corners_mm()[:, :2] * px_per_mm - 0.5
    q = cv2.perspectiveTransform(p.reshape(-1, 1, 2), H).reshape(-1, 2)
    return cv2.GaussianBlur(view, (0, 0), 0.7), q


def test_charuco_corners_carry_their_ids():
    board = Board.charuco((6, 5), 30.0, 22.0, "DICT_5X5_100")
    view, truth = _charuco_view(board)
    d = detect_corners(view, board)
    assert d.found and d.detector == "charuco"
    np.testing.assert_array_equal(d.ids, np.arange(board.n_corners))
    assert np.abs(d.q_px - truth[d.ids]).max() < 0.5


def test_a_partly_hidden_charuco_board_gives_the_corners_it_shows():
    board = Board.charuco((6, 5), 30.0, 22.0, "DICT_5X5_100")
    view, truth = _charuco_view(board, hide_right_half=True)
    d = detect_corners(view, board)
    assert d.found and 6 <= len(d.ids) < board.n_corners
    assert np.all(np.diff(d.ids) > 0)
    assert np.abs(d.q_px - truth[d.ids]).max() < 0.5
    assert np.all(truth[d.ids][:, 0] < 330)


def test_the_saddle_detector_falls_back_to_the_sector_based_search(scene, monkeypatch):
    import mmv.calibration.corners as corners

    monkeypatch.setattr(corners, "_saddle_from_rough", lambda grey, size, rough: None)
    image = scene.render(np.eye(4), np.random.default_rng(6))
    d = detect_corners(image, (6, 6), "saddle")
    assert d.found and d.detector == "sb-window"


# The saddle fit from a prediction this far off, px, lands as close as from the classic corners.
PREDICTION_ERROR_PX = 1.0


@pytest.mark.parametrize("pitch,yaw", [(0.0, 0.0), (10.0, 10.0), (-8.0, 6.0)])
def test_corners_refined_from_a_prediction(scene, pitch, yaw):
    T = T_base_end_from_angles(np.radians(pitch), np.radians(yaw))
    image = scene.render(T, np.random.default_rng(7))
    truth = scene.corners_px(T)
    board = Board((6, 6), scene.config.square_mm)
    rng = np.random.default_rng(8)
    off = rng.normal(size=truth.shape)
    predicted = truth + PREDICTION_ERROR_PX * off / np.linalg.norm(off, axis=1, keepdims=True)
    d = detect_predicted(image, board, predicted)
    assert d.found and d.detector == "predicted", d.reason
    np.testing.assert_array_equal(d.ids, np.arange(36))
    assert np.linalg.norm(d.q_px - truth, axis=1).max() < 0.15


def test_a_wrong_prediction_is_refused(scene):
    T = np.eye(4)
    image = scene.render(T, np.random.default_rng(9))
    truth = scene.corners_px(T)
    board = Board((6, 6), scene.config.square_mm)
    grid = truth.reshape(6, 6, 2)
    step = grid[:, 1] - grid[:, 0]
    cases = {
        # A grid one square along: every corner converges onto its neighbour, and the squares
        # beyond the grid are not the board's.
        "shifted": (grid + step[:, None, :]).reshape(-1, 2),
        # The same corners in a mirrored order (a board seen from its back).
        "mirrored": grid[:, ::-1].reshape(-1, 2),
        "far": truth + 4.0,
    }
    for name, q in cases.items():
        d = detect_predicted(image, board, q)
        assert not d.found and d.reason, name
    edge = truth - truth.min(axis=0) + 1.0
    assert "edge" in detect_predicted(image, board, edge).reason
    charuco = Board.charuco((6, 5), 30.0, 22.0, "DICT_5X5_100")
    assert "chessboards" in detect_predicted(image, charuco, truth).reason


@pytest.mark.parametrize("pitch,yaw", [(0.0, 0.0), (10.0, 10.0), (-8.0, 6.0)])
def test_the_saddle_fit_from_the_half_resolution_search_lands_where_from_the_full(scene, pitch,
                                                                                 yaw):
    import mmv.calibration.corners as corners

    T = T_base_end_from_angles(np.radians(pitch), np.radians(yaw))
    image = scene.render(T, np.random.default_rng(11))
    full = corners._classic_rough(image, (6, 6))
    half = corners._classic_rough(image, (6, 6), corners.ROUGH_SCALE)
    assert full is not None and half is not None
    # The two starts differ (by up to half a pixel), the saddle points they reach do not.
    assert np.linalg.norm(half - full, axis=1).max() > 0.05
    np.testing.assert_allclose(corners._saddle_from_rough(image, (6, 6), half),
                               corners._saddle_from_rough(image, (6, 6), full), atol=1e-3)
    assert detect_corners(image, (6, 6)).detector == "saddle"


def test_a_board_of_small_squares_is_searched_at_full_resolution(monkeypatch):
    import mmv.calibration.corners as corners

    small = Scene(SimConfig(inner_corners=(6, 6), square_mm=14.0, image_noise=2.0, seed=0))
    image = small.render(np.eye(4), np.random.default_rng(12))
    scales = []
    rough = corners._classic_rough
    monkeypatch.setattr(corners, "_classic_rough",
                        lambda grey, size, scale=1.0: scales.append(scale) or
                        rough(grey, size, scale))
    d = detect_corners(image, (6, 6))
    assert d.found and d.detector == "saddle", d.reason
    assert scales == [corners.ROUGH_SCALE, 1.0]
    # 13 px squares: the fit's window is 3 px, so the bound is the classic detector's.
    assert np.linalg.norm(d.q_px - small.corners_px(np.eye(4))[d.ids], axis=1).max() < 0.3


def test_a_wrong_half_resolution_grid_is_searched_again_at_full_resolution(scene, monkeypatch):
    # As in about one view in 60 of the reference sessions: the half-resolution grid puts a
    # corner on its neighbour's, the fit cannot converge there.
    import mmv.calibration.corners as corners

    image = scene.render(np.eye(4), np.random.default_rng(13))
    expected = detect_corners(image, (6, 6))
    rough = corners._classic_rough

    def broken(grey, size, scale=1.0):
        q = rough(grey, size, scale)
        if scale != 1.0:
            q[4:6] = q[10:12]
        return q

    monkeypatch.setattr(corners, "_classic_rough", broken)
    d = detect_corners(image, (6, 6))
    assert d.found and d.detector == "saddle" and d.rejected == ()
    # The same corners (the 6x6 board's order is the motions' to fix, not the search's).
    gap = np.linalg.norm(d.q_px[:, None] - expected.q_px[None], axis=2).min(axis=1)
    assert gap.max() < 1e-3
