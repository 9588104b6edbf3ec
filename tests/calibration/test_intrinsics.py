"""Intrinsics from board views: the distortion model the views determine, its sigmas, and the
warnings when they determine it poorly (issue 23)."""

import numpy as np
import pytest

from mmv.calibration.boards import Board
from mmv.calibration.camera import CameraModel, project_from
from mmv.calibration.geometry import homogeneous, matrix_from_rotvec
from mmv.calibration.intrinsics import calibrate_intrinsics
from mmv.errors import GeometryError, InputError

BOARD = Board((9, 6), 25.0)
SIZE = (640, 480)
K = np.array([[560.0, 0.0, 319.5], [0.0, 560.0, 239.5], [0.0, 0.0, 1.0]])
NOISE_PX = 0.1
# Of a well-spread set of views with NOISE_PX corner noise: fx, fy, cx, cy within this (px).
K_TOLERANCE_PX = 1.5


def views(camera: CameraModel, n: int, seed: int, noise_px: float = NOISE_PX,
          spread: float = 1.0) -> list[np.ndarray]:
    """``n`` views (each (54, 2) px) of BOARD, tilted up to 40 deg, its centre aimed at
    points over ``spread`` of the image (0: the image's centre), wholly inside the image."""
    rng = np.random.default_rng(seed)
    p = BOARD.corners_mm()
    centre = p.mean(axis=0)
    w, h = camera.image_size
    out = []
    while len(out) < n:
        R = matrix_from_rotvec(np.radians(np.r_[rng.uniform(-40, 40, 2), rng.uniform(-30, 30)]))
        aim = np.array([w / 2, h / 2]) + spread * rng.uniform(-0.35, 0.35, 2) * [w, h]
        ray = np.linalg.solve(camera.K, np.r_[aim, 1.0])
        T_cam_board = homogeneous(R, rng.uniform(380, 480) * ray - R @ centre)
        q = project_from(T_cam_board, p, camera)
        if np.all((q > 0) & (q < [w - 1, h - 1])):
            out.append(q + noise_px * rng.standard_normal(q.shape))
    return out


def _calibrate(camera: CameraModel, n: int, seed: int, **kw):
    return calibrate_intrinsics(views(camera, n, seed, **kw), BOARD.corners_mm(), SIZE)


def test_a_lens_without_k3_gets_k3_held_at_zero():
    camera = CameraModel(SIZE, K, np.array([-0.25, 0.1, 0.0, 0.0, 0.0]))
    r = _calibrate(camera, 15, seed=1)
    assert r.free == ("k1", "k2")
    assert r.camera.dist[2:].tolist() == [0.0, 0.0, 0.0]
    assert r.sigma_dist[2:] == (0.0, 0.0, 0.0) and min(r.sigma_dist[:2]) > 0
    np.testing.assert_allclose(r.camera.K, K, atol=K_TOLERANCE_PX)
    assert r.warnings == ()


def test_a_lens_whose_views_determine_k3_keeps_it():
    camera = CameraModel(SIZE, K, np.array([-0.35, 0.3, 0.0, 0.0, -0.3]))
    r = _calibrate(camera, 25, seed=2)
    assert "k3" in r.free and "p1" not in r.free
    assert abs(r.camera.dist[4] - -0.3) < 3 * r.sigma_dist[4]
    np.testing.assert_allclose(r.camera.K, K, atol=K_TOLERANCE_PX)


def test_tangential_terms_are_added_when_the_lens_has_them():
    camera = CameraModel(SIZE, K, np.array([-0.2, 0.08, 0.003, -0.002, 0.0]))
    r = _calibrate(camera, 15, seed=3)
    assert {"p1", "p2"} <= set(r.free)
    np.testing.assert_allclose(r.camera.dist[2:4], [0.003, -0.002], atol=3e-4)


def test_noise_free_views_give_the_camera_to_float32_rounding():
    """OpenCV takes float32 corners: exact to their rounding (1e-5 px at 640 px), not 1e-9."""
    camera = CameraModel(SIZE, K, np.array([-0.25, 0.1, 0.0, 0.0, 0.0]))
    r = calibrate_intrinsics(views(camera, 12, seed=4, noise_px=0.0), BOARD.corners_mm(), SIZE)
    assert r.free == ("k1", "k2")
    np.testing.assert_allclose(r.camera.K, K, atol=1e-3)
    np.testing.assert_allclose(r.camera.dist, camera.dist, atol=1e-6)
    assert r.rms_px < 1e-4


def test_the_sigmas_match_the_spread_over_repeats():
    """OpenCV's 1-sigma of fx against the spread of fx over noisy repeats of one geometry."""
    camera = CameraModel(SIZE, K, np.array([-0.25, 0.1, 0.0, 0.0, 0.0]))
    clean = views(camera, 10, seed=5, noise_px=0.0)
    rng = np.random.default_rng(6)
    fx, sigma = [], []
    for _ in range(20):
        noisy = [q + NOISE_PX * rng.standard_normal(q.shape) for q in clean]
        r = calibrate_intrinsics(noisy, BOARD.corners_mm(), SIZE, distortion="k1 k2")
        fx.append(r.camera.K[0, 0])
        sigma.append(r.sigma_K_px[0])
    # 20 repeats estimate a standard deviation to about +-16 % (1 sigma): 0.6 .. 1.6 is wide.
    assert 0.6 < np.std(fx, ddof=1) / np.mean(sigma) < 1.6


def test_few_views_of_a_small_board_area_are_warned_about():
    camera = CameraModel(SIZE, K, np.array([-0.25, 0.1, 0.0, 0.0, 0.0]))
    r = _calibrate(camera, 5, seed=7, spread=0.0)
    assert any("rest on 5 views" in w for w in r.warnings), r.warnings
    assert any("of the image over all views" in w for w in r.warnings), r.warnings
    assert r.coverage < 0.5
    assert r.held_out_rms_px is not None and r.held_out_rms_px > r.rms_px


def test_a_poorly_determined_focal_length_is_warned_about():
    """Fronto-parallel views: nothing foreshortens, so f trades against the distance."""
    camera = CameraModel(SIZE, K, np.zeros(5))
    rng = np.random.default_rng(8)
    p = BOARD.corners_mm()
    shots = []
    for dx, dy in [(-60, -40), (60, -40), (-60, 40), (60, 40), (0, 0), (0, 40)]:
        R = matrix_from_rotvec(np.radians([rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0]))
        T = homogeneous(R, np.array([dx, dy, 400.0]) - R @ p.mean(axis=0))
        shots.append(project_from(T, p, camera) + 0.3 * rng.standard_normal((len(p), 2)))
    r = calibrate_intrinsics(shots, p, SIZE)
    assert any("focal length is known to" in w for w in r.warnings), r.warnings


def test_the_summary_gives_the_sigmas_and_what_was_held():
    camera = CameraModel(SIZE, K, np.array([-0.25, 0.1, 0.0, 0.0, 0.0]))
    line = _calibrate(camera, 15, seed=1).summary()
    assert line.startswith("intrinsics: fx 5") and "+-" in line
    assert "p1 p2 k3 held at 0" in line and "held-out" in line


@pytest.mark.parametrize("distortion", ["k2", "k1 k3", "k1 p1", "k1 k2 k4 k5 k6", "k1 x"])
def test_a_distortion_model_of_other_terms_is_refused(distortion):
    with pytest.raises(InputError, match="must be k1 and any of"):
        calibrate_intrinsics([np.zeros((54, 2))] * 3, BOARD.corners_mm(), SIZE, distortion)


def test_two_views_are_too_few():
    with pytest.raises(GeometryError, match="at least 3 views"):
        calibrate_intrinsics([np.zeros((54, 2))] * 2, BOARD.corners_mm(), SIZE)
