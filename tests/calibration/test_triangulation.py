"""Triangulation against simulated views of the reference platform and against scipy."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.stats import chi2

from mmv.calibration.camera import CameraModel
from mmv.calibration.geometry import (
    T_base_end_from_angles,
    homogeneous,
    invert,
    project_to_so3,
    transform_points,
)
from mmv.calibration.triangulation import project, triangulate
from mmv.errors import GeometryError, InputError

K = np.array([[570.0, 0.0, 359.5], [0.0, 570.0, 287.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.25, 0.1, 0.0, 0.0, 0.0])
CAMERA = CameraModel((720, 576), K, DIST)
X = homogeneous(
    project_to_so3(np.array([[-1.0, 0.0, 0.0], [0.0, -0.94, -0.33], [0.0, -0.33, 0.94]])),
    [1.5, -27.6, 40.3],
)
# (pitch, yaw) in degrees: three stations ~10 deg apart about the module centre, and a fourth.
STATIONS_DEG = [(-5.0, -5.0), (5.0, -5.0), (0.0, 5.0), (5.0, 5.0)]


def poses(stations_deg, X=X):
    return [T_base_end_from_angles(np.radians(p), np.radians(y)) @ X for p, y in stations_deg]


def board_base_mm(T_base_cam0):
    """6 x 6 corners of 30 mm squares, centred 700 mm in front of the first camera."""
    g = np.array([[c * 30.0, r * 30.0, 0.0] for r in range(6) for c in range(6)]) - [75, 75, 0]
    return transform_points(T_base_cam0, g + [0.0, 0.0, 700.0])


def cv_project(p_base, T_base_cam):
    """Pixels by OpenCV directly: the reference the library's projection is checked against."""
    T_cam_base = invert(T_base_cam)
    rvec, _ = cv2.Rodrigues(T_cam_base[:3, :3])
    q, _ = cv2.projectPoints(p_base.reshape(-1, 1, 3), rvec, T_cam_base[:3, 3], K, DIST)
    return q.reshape(-1, 2)


@pytest.fixture
def scene():
    Ts = poses(STATIONS_DEG[:3])
    P = board_base_mm(Ts[0])
    return Ts, P, [cv_project(P, T) for T in Ts]


def test_project_matches_opencv(scene):
    Ts, P, qs = scene
    for T, q in zip(Ts, qs, strict=True):
        np.testing.assert_allclose(project(P, T, CAMERA), q, atol=1e-12)


@pytest.mark.parametrize("n_views", [2, 3, 4])
def test_noise_free_views_give_truth(n_views):
    Ts = poses(STATIONS_DEG[:n_views])
    P = board_base_mm(Ts[0])
    res = triangulate([cv_project(P, T) for T in Ts], Ts, CAMERA)
    assert np.abs(res.points_base_mm - P).max() < 1e-6
    assert res.reprojection_rms_px.max() < 1e-9
    np.testing.assert_array_equal(res.n_views, n_views)


def test_ray_angle_is_the_parallax_at_the_true_point(scene):
    Ts, P, qs = scene
    res = triangulate(qs, Ts, CAMERA)
    rays = [P - T[:3, 3] for T in Ts]
    expected = np.zeros(len(P))
    for a in range(3):
        for b in range(a + 1, 3):
            cos = np.sum(rays[a] * rays[b], axis=1) / (
                np.linalg.norm(rays[a], axis=1) * np.linalg.norm(rays[b], axis=1)
            )
            expected = np.maximum(expected, np.degrees(np.arccos(np.clip(cos, -1, 1))))
    np.testing.assert_allclose(res.max_ray_angle_deg, expected, atol=1e-6)


def test_corner_missing_in_one_view_uses_the_others(scene):
    Ts, P, qs = scene
    qs = [q.copy() for q in qs]
    qs[1][7] = np.nan
    res = triangulate(qs, Ts, CAMERA)
    assert res.n_views[7] == 2
    assert np.abs(res.points_base_mm - P).max() < 1e-6


def numeric_jacobian(p, T, h_mm=1e-4):
    """(2, 3) px/mm of OpenCV's projection by central differences, independent of the library."""
    cols = [
        (cv_project((p + e)[None], T) - cv_project((p - e)[None], T))[0] / (2 * h_mm)
        for e in np.eye(3) * h_mm
    ]
    return np.column_stack(cols)


def test_noisy_points_within_their_first_order_covariance(scene):
    """0.1 px Gaussian noise: each error, whitened by the propagated covariance
    sigma^2 (J^T J)^-1, stays inside the chi-square(3) quantile of 1 - 1e-4 (one point in
    10 000 may exceed it; the seed fixes the draw). The bound in mm is that radius along the
    weakest (depth) direction: about 50 mm here, since the parallax is under 1 deg."""
    Ts, P, qs = scene
    sigma_px = 0.1
    rng = np.random.default_rng(20240611)
    noisy = [q + rng.normal(0.0, sigma_px, q.shape) for q in qs]
    res = triangulate(noisy, Ts, CAMERA)
    err = res.points_base_mm - P
    radius2 = chi2.ppf(1 - 1e-4, df=3)
    for i in range(len(P)):
        J = np.vstack([numeric_jacobian(P[i], T) for T in Ts])
        cov_mm2 = sigma_px**2 * np.linalg.inv(J.T @ J)
        assert err[i] @ np.linalg.solve(cov_mm2, err[i]) < radius2
        bound_mm = np.sqrt(radius2 * np.linalg.eigvalsh(cov_mm2).max())
        assert np.linalg.norm(err[i]) < bound_mm
    assert np.all(res.reprojection_rms_px < 5 * sigma_px)


def test_refinement_matches_scipy_least_squares_on_the_same_cost(scene):
    Ts, P, qs = scene
    rng = np.random.default_rng(7)
    noisy = [q + rng.normal(0.0, 0.5, q.shape) for q in qs]
    res = triangulate(noisy, Ts, CAMERA)
    for i in range(0, len(P), 5):
        fit = least_squares(
            lambda p, i=i: np.concatenate(
                [cv_project(p[None], T)[0] - q[i] for T, q in zip(Ts, noisy, strict=True)]
            ),
            P[i] + [3.0, -2.0, 20.0],
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
        )
        # The cost is flat along the rays (depth): scipy's trust region stops within 1e-13 of
        # the minimum's cost but 5e-5 to 8e-5 mm from it, as numpy and scipy versions go. So
        # ours must be as low, and the points equal to what that flatness
        # allows (1e-3 mm), not to scipy's last digits.
        residual = lambda p, i=i: np.concatenate(  # noqa: E731
            [cv_project(p[None], T)[0] - q[i] for T, q in zip(Ts, noisy, strict=True)])
        ours = 0.5 * np.sum(residual(res.points_base_mm[i]) ** 2)
        assert ours <= fit.cost * (1 + 1e-12)
        np.testing.assert_allclose(res.points_base_mm[i], fit.x, atol=1e-3)
        np.testing.assert_allclose(
            res.reprojection_rms_px[i], np.sqrt(2 * fit.cost / len(Ts)), atol=1e-9
        )


def test_near_parallel_rays_name_the_angle():
    # A camera centred on the module's rotation centre only turns: no baseline, no depth.
    X_no_lever = homogeneous(X[:3, :3], [0.0, 0.0, 0.05])
    Ts = poses(STATIONS_DEG[:3], X_no_lever)
    P = board_base_mm(Ts[0])
    with pytest.raises(GeometryError, match=r"largest ray angle of [0-9.e-]+ deg"):
        triangulate([cv_project(P, T) for T in Ts], Ts, CAMERA)


def test_min_ray_angle_threshold_is_a_parameter(scene):
    Ts, P, qs = scene
    with pytest.raises(GeometryError, match=r"below min_ray_angle_deg = 5 deg"):
        triangulate(qs, Ts, CAMERA, min_ray_angle_deg=5.0)


def test_fewer_than_two_views(scene):
    Ts, P, qs = scene
    with pytest.raises(GeometryError, match="at least two views, got 1"):
        triangulate(qs[:1], Ts[:1], CAMERA)


def test_corner_seen_once(scene):
    Ts, P, qs = scene
    qs = [q.copy() for q in qs]
    qs[0][3] = np.nan
    qs[2][3] = np.nan
    with pytest.raises(GeometryError, match=r"corners \[3\] are seen in fewer than two views"):
        triangulate(qs, Ts, CAMERA)


def test_point_behind_a_camera(scene):
    Ts, P, qs = scene
    # Views that look at the board from behind: each turned half a turn about its own y axis.
    flipped = [T @ homogeneous(np.diag([-1.0, 1.0, -1.0])) for T in Ts]
    with pytest.raises(GeometryError, match="behind camera"):
        triangulate([cv_project(P, T) for T in flipped], flipped, CAMERA)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda qs, Ts: (qs, Ts[:2]), "3 views but T_base_cam has 2 poses"),
        (lambda qs, Ts: ([np.c_[q, q[:, :1]] for q in qs], Ts), r"q_px\[0\] must be \(N, 2\)"),
        (lambda qs, Ts: ([qs[0], qs[1][:5], qs[2]], Ts), r"q_px\[1\] has 5 corners"),
        (lambda qs, Ts: (qs, [Ts[0], Ts[1][:3], Ts[2]]), r"T_base_cam\[1\] must be a finite"),
        (lambda qs, Ts: ([np.where(np.arange(2) == 0, np.nan, q) for q in qs], Ts), "one NaN"),
        (lambda qs, Ts: ([np.full_like(q, np.inf) for q in qs], Ts), "infinite"),
    ],
)
def test_bad_views(scene, change, match):
    Ts, P, qs = scene
    qs_bad, Ts_bad = change(qs, Ts)
    with pytest.raises(InputError, match=match):
        triangulate(qs_bad, Ts_bad, CAMERA)


def test_bad_camera(scene):
    Ts, P, qs = scene
    nan_K = K.copy()
    nan_K[0, 0] = np.nan
    with pytest.raises(InputError, match="the camera's K and dist must be finite"):
        triangulate(qs, Ts, CameraModel((720, 576), nan_K, DIST))
    with pytest.raises(InputError, match="the camera's K and dist must be finite"):
        triangulate(qs, Ts, CameraModel((720, 576), K, np.r_[DIST[:4], np.inf]))


def test_project_bad_points(scene):
    Ts, P, _ = scene
    with pytest.raises(InputError, match=r"p_base_mm must be \(N, 3\)"):
        project(P[:, :2], Ts[0], CAMERA)
    with pytest.raises(InputError, match="T_base_cam must be a finite"):
        project(P, Ts[0][:3], CAMERA)
