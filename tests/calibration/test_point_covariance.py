"""The predicted 1-sigma of triangulated points against a Monte Carlo spread."""

import numpy as np
import pytest

from mmv.calibration.geometry import T_base_end_from_angles, matrix_from_rotvec
from mmv.calibration.triangulation import point_covariances, triangulate
from mmv.errors import InputError
from mmv.simulator import Scene, SimConfig

ANGLES_DEG = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]


@pytest.fixture(scope="module")
def triple():
    scene = Scene(SimConfig(distance_mm=700.0))
    T_be = [T_base_end_from_angles(*np.radians(a)) for a in ANGLES_DEG]
    q = [scene.corners_px(T) for T in T_be]
    return scene, T_be, q


def _points(scene, q, T_be, X=None):
    X = scene.X if X is None else X
    cam = scene.camera
    return triangulate(q, [T @ X for T in T_be], cam.K, cam.dist).points_base_mm


def _variance_along(cov, samples):
    """Predicted and observed variance along each point's largest axis: (N,), (N,)."""
    w, v = np.linalg.eigh(cov)
    axis = v[:, :, -1]
    centred = samples - samples.mean(axis=0)
    return w[:, -1], np.mean(np.einsum("tni,ni->tn", centred, axis) ** 2, axis=0)


def test_corner_noise_part_matches_monte_carlo(triple):
    scene, T_be, q = triple
    sigma = 0.1
    cov = point_covariances(q, T_be, scene.X, scene.camera.K, scene.camera.dist,
                            corner_sigma_px=sigma)
    rng = np.random.default_rng(1)
    samples = np.array([_points(scene, [v + rng.normal(0, sigma, v.shape) for v in q], T_be)
                        for _ in range(300)])
    predicted, observed = _variance_along(cov, samples)
    # 300 trials give a variance to about +-8% (1 sigma); allow 25% per point on the median.
    assert np.median(observed / predicted) == pytest.approx(1.0, abs=0.1)
    assert np.all(np.abs(observed / predicted - 1) < 0.35)
    # Depth dominates: the largest axis is near the viewing direction, tens of times the rest.
    w = np.linalg.eigvalsh(cov)
    assert np.all(w[:, -1] > 20 * w[:, -2])


def test_hand_eye_part_matches_monte_carlo(triple):
    scene, T_be, q = triple
    C = np.diag([np.radians(0.01)] * 3 + [0.2] * 3) ** 2
    cov = point_covariances(q, T_be, scene.X, scene.camera.K, scene.camera.dist,
                            corner_sigma_px=0.0, X_covariance=C)
    rng = np.random.default_rng(2)
    samples = []
    for _ in range(300):
        d = rng.multivariate_normal(np.zeros(6), C)
        X = scene.X.copy()
        X[:3, :3] = matrix_from_rotvec(d[:3]) @ scene.X[:3, :3]
        X[:3, 3] += d[3:]
        samples.append(_points(scene, q, T_be, X))
    predicted, observed = _variance_along(cov, np.array(samples))
    assert np.median(observed / predicted) == pytest.approx(1.0, abs=0.1)


def test_joint_angle_part_needs_the_angles(triple):
    scene, T_be, q = triple
    cam = scene.camera
    with pytest.raises(InputError, match="joint_angles_rad must give"):
        point_covariances(q, T_be, scene.X, cam.K, cam.dist, corner_sigma_px=0.1,
                          joint_sigma_rad=1e-4)
    angles = [tuple(np.radians(a)) for a in ANGLES_DEG]
    with_joints = point_covariances(q, T_be, scene.X, cam.K, cam.dist, corner_sigma_px=0.1,
                                    joint_angles_rad=angles, joint_sigma_rad=np.radians(0.01))
    without = point_covariances(q, T_be, scene.X, cam.K, cam.dist, corner_sigma_px=0.1)
    assert np.all(np.trace(with_joints, axis1=1, axis2=2) > np.trace(without, axis1=1, axis2=2))
