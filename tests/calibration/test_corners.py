import numpy as np
import pytest

from mmv.calibration.corners import canonical_order, detect_corners, grid_symmetries
from mmv.calibration.geometry import t_base_end
from mmv.errors import InputError
from mmv.simulator import Scene, SimConfig


def _grid(cols, rows, angle_deg=5.0):
    c, r = np.meshgrid(np.arange(cols), np.arange(rows))
    q = np.stack([c.ravel() * 30.0, r.ravel() * 30.0], 1)
    a = np.radians(angle_deg)
    return q @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) + [200, 150]


@pytest.mark.parametrize("size", [(6, 6), (7, 6), (4, 9)])
def test_canonical_order_undoes_every_grid_symmetry(size):
    q = _grid(*size)
    for perm in grid_symmetries(size):
        np.testing.assert_array_equal(canonical_order(q[perm], size), q)


def test_square_grids_have_eight_symmetries_and_others_four():
    assert len(grid_symmetries((6, 6))) == 8
    assert len(grid_symmetries((7, 6))) == 4


@pytest.fixture(scope="module")
def scene():
    return Scene(SimConfig(inner_corners=(6, 6), image_noise=2.0, seed=0))


@pytest.mark.parametrize("detector,bound_px", [("sb", 0.15), ("classic", 0.3)])
def test_detection_on_rendered_images_is_subpixel_and_ordered(scene, detector, bound_px):
    rng = np.random.default_rng(5)
    for pitch, yaw in [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (-8.0, 6.0)]:
        T = t_base_end(np.radians(pitch), np.radians(yaw))
        d = detect_corners(scene.render(T, rng), (6, 6), detector)
        assert d.found, d.reason
        err = np.linalg.norm(d.q_px - scene.corners_px(T), axis=1)
        assert err.max() < bound_px


def test_board_not_found_is_a_result(scene):
    image = scene.render(np.eye(4), np.random.default_rng(0))
    d = detect_corners(image, (7, 5))
    assert not d.found and d.q_px is None and "7x5" in d.reason


def test_unknown_detector():
    with pytest.raises(InputError, match="unknown corner detector"):
        detect_corners(np.zeros((10, 10), np.uint8), (6, 6), "magic")
