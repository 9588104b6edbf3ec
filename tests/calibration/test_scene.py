"""Scene points by calibrated motion stereo (calibration/scene.py): matches along the
epipolar lines the poses predict, the third view's check, triangulation."""

import numpy as np
import pytest

from mmv.calibration.camera import CameraModel, undistort_exact
from mmv.calibration.geometry import T_base_end_from_angles, homogeneous, invert, rot_x
from mmv.calibration.scene import Features, epipolar_matches, match_scene
from mmv.calibration.triangulation import project
from mmv.errors import InputError

CAMERA = CameraModel((720, 576), np.array([[570.0, 0, 359.5], [0, 570.0, 287.5], [0, 0, 1]]),
                     np.array([-0.25, 0.1, 0, 0, 0]))
X = homogeneous(rot_x(np.radians(-20.0)), np.array([1.5, -28.0, 40.0]))
# The paper's triple: home, then pitch +10 deg, then yaw +10 deg.
POSES = [T_base_end_from_angles(*np.radians(a)) @ X for a in ((0, 0), (10, 0), (10, 10))]


def _scene(n: int, rng) -> np.ndarray:
    """n points 0.5-1.5 m in front of the home camera, seen by all three views."""
    T = POSES[0]
    depth = rng.uniform(500, 1500, n)
    uv = np.stack([rng.uniform(200, 520, n), rng.uniform(150, 430, n)], 1)
    rays = np.concatenate([undistort_exact(uv, CAMERA), np.ones((n, 1))], 1)
    p_cam = rays * depth[:, None]
    return p_cam @ T[:3, :3].T + T[:3, 3]


def _features(points: np.ndarray, T_base_cam: np.ndarray, descriptors: np.ndarray,
              noise_px: float, rng) -> Features:
    xy = project(points, T_base_cam, CAMERA) + rng.normal(0, noise_px, (len(points), 2))
    rays = np.concatenate([undistort_exact(xy, CAMERA), np.ones((len(xy), 1))], 1)
    return Features(xy, descriptors.astype(np.float32), rays)


def test_features_are_matched_along_their_epipolar_lines_and_triangulated():
    rng = np.random.default_rng(0)
    points = _scene(400, rng)
    desc = rng.normal(size=(len(points), 128))
    # Each view sees the points in its own order, its descriptors a little noisy.
    feats, orders = [], []
    for T in POSES:
        order = rng.permutation(len(points))
        feats.append(_features(points[order], T, desc[order] + rng.normal(0, 0.05, desc.shape),
                               0.1, rng))
        orders.append(order)
    m = match_scene(feats, POSES, CAMERA, (300.0, 3000.0), 1.5)
    # Every match is the right point, and nearly every point is matched.
    truth = orders[0][m.first_index]
    assert len(m.first_index) > 0.95 * len(points)
    for j in (1, 2):
        matched = orders[j][np.argmin(np.linalg.norm(
            feats[j].xy[None] - m.q_px[j][:, None], axis=2), axis=1)]
        np.testing.assert_array_equal(matched, truth)
    err = np.linalg.norm(m.points_base_mm - points[truth], axis=1)
    depth = np.linalg.norm(points[truth] - POSES[0][:3, 3], axis=1)
    assert np.median(err / depth) < 0.02


def test_a_match_the_third_view_does_not_confirm_is_refused():
    rng = np.random.default_rng(1)
    points = _scene(60, rng)
    desc = rng.normal(size=(len(points), 128))
    feats = [_features(points, T, desc, 0.05, rng) for T in POSES]
    # In the third view each point's feature is moved 6 px off its epipolar line from the
    # first view: the descriptors still agree, the geometry does not.
    T = invert(POSES[2]) @ POSES[0]
    lines = np.cross(T[:3, 3][None], feats[0].rays @ T[:3, :3].T)
    normal = lines[:, :2] / np.linalg.norm(lines[:, :2], axis=1)[:, None]
    xy = feats[2].xy + 6.0 * normal
    moved = Features(xy, feats[2].descriptors,
                     np.concatenate([undistort_exact(xy, CAMERA), np.ones((60, 1))], 1))
    m = match_scene([feats[0], feats[1], moved], POSES, CAMERA, (300.0, 3000.0), 1.5)
    assert len(m.first_index) == 0
    assert m.two_view_only + m.refused_third_view == 60


def test_the_nearest_descriptor_off_the_epipolar_line_is_not_taken():
    rng = np.random.default_rng(2)
    points = _scene(2, rng)
    desc = rng.normal(size=(2, 128))
    first = _features(points[:1], POSES[0], desc[:1], 0.0, rng)
    # The other view: the true point with a worse descriptor, and a perfect descriptor far
    # off the line.
    true_xy = project(points[:1], POSES[1], CAMERA)
    xy = np.concatenate([true_xy, true_xy + np.array([[40.0, 40.0]])])
    other = Features(xy, np.concatenate([desc[:1] + 0.5, desc[:1]]).astype(np.float32),
                     np.concatenate([undistort_exact(xy, CAMERA), np.ones((2, 1))], 1))
    match = epipolar_matches(first, other, invert(POSES[1]) @ POSES[0], CAMERA,
                             (300.0, 3000.0), 1.5)
    assert list(match) == [0]


def test_scene_points_need_three_views_and_a_depth_range():
    f = Features(np.empty((0, 2)), np.empty((0, 128), np.float32), np.empty((0, 3)))
    with pytest.raises(InputError, match="at least 3 views"):
        match_scene([f, f], POSES[:2], CAMERA, (300.0, 3000.0), 1.5)
    with pytest.raises(InputError, match="0 < near < far"):
        match_scene([f, f, f], POSES, CAMERA, (3000.0, 300.0), 1.5)


def test_a_uniform_place_along_the_line_does_not_hide_the_match():
    import cv2

    from mmv.calibration.scene import find_pixel

    pinhole = CameraModel((720, 576), CAMERA.K, np.zeros(5))
    rng = np.random.default_rng(3)
    texture = cv2.GaussianBlur(rng.normal(128, 40, (576, 720)).astype(np.float32), (0, 0), 2)
    first = np.clip(texture, 0, 255).astype(np.uint8)
    # The other camera 10 mm to the right: a point at 190 mm moves 30 px left. A uniform grey
    # block lies further along the line (farther points), where the correlation is 0 / 0.
    other = np.roll(first, -30, axis=1)
    other[270:311, 340:385] = 128
    T = np.eye(4)
    T[0, 3] = -10.0
    m = find_pixel(first, other, (360.0, 290.0), T, pinhole, (150.0, 20000.0))
    assert m.failure == "" and m.correlation > 0.9
    assert m.depth_mm == pytest.approx(190.0, rel=0.02)
