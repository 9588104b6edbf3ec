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
    return triangulate(q, [T @ X for T in T_be], cam).points_base_mm


def _variance_along(cov, samples):
    """Predicted and observed variance along each point's largest axis: (N,), (N,)."""
    w, v = np.linalg.eigh(cov)
    axis = v[:, :, -1]
    centred = samples - samples.mean(axis=0)
    return w[:, -1], np.mean(np.einsum("tni,ni->tn", centred, axis) ** 2, axis=0)


def test_corner_noise_part_matches_monte_carlo(triple):
    scene, T_be, q = triple
    sigma = 0.1
    cov = point_covariances(q, T_be, scene.X, scene.camera,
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
    cov = point_covariances(q, T_be, scene.X, scene.camera,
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
        point_covariances(q, T_be, scene.X, cam, corner_sigma_px=0.1,
                          joint_sigma_rad=1e-4)
    angles = [tuple(np.radians(a)) for a in ANGLES_DEG]
    with_joints = point_covariances(q, T_be, scene.X, cam, corner_sigma_px=0.1,
                                    joint_angles_rad=angles, joint_sigma_rad=np.radians(0.01))
    without = point_covariances(q, T_be, scene.X, cam, corner_sigma_px=0.1)
    assert np.all(np.trace(with_joints, axis1=1, axis2=2) > np.trace(without, axis1=1, axis2=2))


def _central_differences(q, T_be, X, camera, corner_sigma_px, X_covariance, angles,
                         joint_sigma_rad):
    """The covariance by central differences of triangulate itself: 37 triangulations for a
    triple (the library's form before the analytic one), the reference here."""
    def points(q_views, X_, T_views):
        return triangulate(q_views, [T @ X_ for T in T_views], camera).points_base_mm

    n = q[0].shape[0]
    cov = np.zeros((n, 3, 3))

    def add(derivative, variance):
        cov[:] += variance * derivative[:, :, None] * derivative[:, None, :]

    h_px = 1e-3
    for j in range(len(q)):
        for c in range(2):
            plus = [v.copy() for v in q]
            minus = [v.copy() for v in q]
            plus[j][:, c] += h_px
            minus[j][:, c] -= h_px
            add((points(plus, X, T_be) - points(minus, X, T_be)) / (2 * h_px),
                corner_sigma_px**2)
    steps = np.array([1e-6] * 3 + [1e-3] * 3)
    D = np.zeros((n, 3, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = steps[k]
        shifted = []
        for sign in (1.0, -1.0):
            Xk = X.copy()
            Xk[:3, :3] = matrix_from_rotvec(sign * d[:3]) @ X[:3, :3]
            Xk[:3, 3] = X[:3, 3] + sign * d[3:]
            shifted.append(points(q, Xk, T_be))
        D[:, :, k] = (shifted[0] - shifted[1]) / (2 * steps[k])
    cov += D @ X_covariance @ np.transpose(D, (0, 2, 1))
    h = 1e-6
    for j, (pitch, yaw) in enumerate(angles):
        for axis in range(2):
            shifted = []
            for sign in (1.0, -1.0):
                views = list(T_be)
                views[j] = T_base_end_from_angles(pitch + sign * h * (axis == 0),
                                                  yaw + sign * h * (axis == 1))
                shifted.append(points(q, X, views))
            add((shifted[0] - shifted[1]) / (2 * h), joint_sigma_rad**2)
    return cov


# The analytic form drops the terms in the residuals times second derivatives, which grow
# with the corner noise; central differences carry their own truncation and rounding. Per
# point, |C_analytic - C_differences| / |C_differences| (Frobenius norms): noise-free, both are
# the same derivative; at 0.1 px of corner noise (this rig's is 0.04 px) the hand-eye part,
# whose first-order effect partly cancels between the views, is the loosest.
NOISE_FREE_TOLERANCE = 1e-5
NOISY_TOLERANCE = {"corners": 1e-3, "hand-eye": 1e-2, "encoders": 1e-3}


@pytest.mark.parametrize("noise_px", [0.0, 0.1])
def test_analytic_propagation_matches_central_differences(triple, noise_px):
    scene, T_be, q = triple
    cam = scene.camera
    rng = np.random.default_rng(3)
    q = [v + rng.normal(0, noise_px, v.shape) for v in q]
    C = np.diag([np.radians(0.01)] * 3 + [0.2] * 3) ** 2
    angles = [tuple(np.radians(a)) for a in ANGLES_DEG]
    no_X = np.zeros((6, 6))
    # Each source alone, so that one does not hide another's error, then all three.
    cases = {"corners": (dict(corner_sigma_px=0.1), (0.1, no_X, angles, 0.0)),
             "hand-eye": (dict(corner_sigma_px=0.0, X_covariance=C), (0.0, C, angles, 0.0)),
             "encoders": (dict(corner_sigma_px=0.0, joint_angles_rad=angles,
                               joint_sigma_rad=1e-4), (0.0, no_X, angles, 1e-4)),
             "all": (dict(corner_sigma_px=0.1, X_covariance=C, joint_angles_rad=angles,
                          joint_sigma_rad=1e-4), (0.1, C, angles, 1e-4))}
    for source, (kwargs, reference_args) in cases.items():
        analytic = point_covariances(q, T_be, scene.X, cam, **kwargs)
        reference = _central_differences(q, T_be, scene.X, cam, *reference_args)
        gap = np.linalg.norm(analytic - reference, axis=(1, 2)) / \
            np.linalg.norm(reference, axis=(1, 2))
        tolerance = NOISE_FREE_TOLERANCE if noise_px == 0 else \
            NOISY_TOLERANCE.get(source, max(NOISY_TOLERANCE.values()))
        assert gap.max() < tolerance, source


def test_given_points_skip_the_triangulation(triple):
    scene, T_be, q = triple
    cam = scene.camera
    p = _points(scene, q, T_be)
    assert np.array_equal(
        point_covariances(q, T_be, scene.X, cam, corner_sigma_px=0.1,
                          points_base_mm=p),
        point_covariances(q, T_be, scene.X, cam, corner_sigma_px=0.1))
