"""The predicted 1-sigma of triangulated points against a Monte Carlo spread."""

import numpy as np
import pytest

from mmv.calibration.geometry import T_base_end_from_angles, matrix_from_rotvec
from mmv.calibration.triangulation import point_covariances, point_errors, triangulate
from mmv.errors import InputError
from mmv.sim.world import Scene, SimConfig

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


def _view_pose_differences(q, T_be, X, camera, view_covariances):
    """The view-pose part by central differences of triangulate: each view's reading moved
    as ``[Exp(rho) R, t + kappa]``."""
    def points(T_views):
        return triangulate(q, [T @ X for T in T_views], camera).points_base_mm

    cov = np.zeros((q[0].shape[0], 3, 3))
    steps = np.array([1e-6] * 3 + [1e-3] * 3)
    for j, C in enumerate(view_covariances):
        D = np.zeros((q[0].shape[0], 3, 6))
        for k in range(6):
            d = np.zeros(6)
            d[k] = steps[k]
            shifted = []
            for sign in (1.0, -1.0):
                views = [T.copy() for T in T_be]
                views[j][:3, :3] = matrix_from_rotvec(sign * d[:3]) @ T_be[j][:3, :3]
                views[j][:3, 3] = T_be[j][:3, 3] + sign * d[3:]
                shifted.append(points(views))
            D[:, :, k] = (shifted[0] - shifted[1]) / (2 * steps[k])
        cov += D @ C @ np.transpose(D, (0, 2, 1))
    return cov


# Random full covariances weigh the pose perturbations whose first-order effects cancel
# between the views, as the hand-eye part's do, more than a robot's own figures do (0.05% at
# a diagonal one); at 0.1 px the dropped terms reach 0.5-1.2% over seeds 0-3.
NOISY_VIEW_POSE_TOLERANCE = 2e-2


@pytest.mark.parametrize("noise_px", [0.0, 0.1])
def test_view_pose_part_matches_central_differences(triple, noise_px):
    """A robot's pose reading, uncertain per view: a full covariance (as an inverted reading
    gives eye-to-hand), different in each view, so that a mix-up of views or frames shows."""
    scene, T_be, q = triple
    rng = np.random.default_rng(4)
    q = [v + rng.normal(0, noise_px, v.shape) for v in q]
    covariances = []
    for _ in range(len(T_be)):
        A = rng.normal(size=(6, 6)) * np.array([np.radians(0.02)] * 3 + [0.1] * 3)[:, None]
        covariances.append(A @ A.T)
    analytic = point_covariances(q, T_be, scene.X, scene.camera, corner_sigma_px=0.0,
                                 view_covariances=covariances)
    reference = _view_pose_differences(q, T_be, scene.X, scene.camera, covariances)
    gap = np.linalg.norm(analytic - reference, axis=(1, 2)) / \
        np.linalg.norm(reference, axis=(1, 2))
    assert gap.max() < (NOISE_FREE_TOLERANCE if noise_px == 0 else NOISY_VIEW_POSE_TOLERANCE)


def test_view_pose_part_matches_monte_carlo(triple):
    scene, T_be, q = triple
    sigma = np.array([np.radians(0.02)] * 3 + [0.1] * 3)
    C = np.diag(sigma**2)
    cov = point_covariances(q, T_be, scene.X, scene.camera, corner_sigma_px=0.0,
                            view_covariances=[C] * len(T_be))
    rng = np.random.default_rng(5)
    samples = []
    for _ in range(300):
        views = []
        for T in T_be:
            d = rng.normal(0, sigma)
            V = T.copy()
            V[:3, :3] = matrix_from_rotvec(d[:3]) @ T[:3, :3]
            V[:3, 3] += d[3:]
            views.append(V)
        samples.append(_points(scene, q, views))
    predicted, observed = _variance_along(cov, np.array(samples))
    assert np.median(observed / predicted) == pytest.approx(1.0, abs=0.1)


def test_view_covariances_are_checked(triple):
    scene, T_be, q = triple
    with pytest.raises(InputError, match="view_covariances: 2 for 3 views"):
        point_covariances(q, T_be, scene.X, scene.camera, corner_sigma_px=0.1,
                          view_covariances=[np.eye(6)] * 2)
    with pytest.raises(InputError, match=r"view_covariances\[1\] must be a finite \(6, 6\)"):
        point_covariances(q, T_be, scene.X, scene.camera, corner_sigma_px=0.1,
                          view_covariances=[np.eye(6), np.eye(3), np.eye(6)])


def test_expected_residuals_match_monte_carlo(triple):
    """The residuals the error sources leave after the refinement: corner noise (2V - 3
    degrees of freedom per point), X and each view's pose, against their mean over trials."""
    scene, T_be, q = triple
    sigma_px = 0.05
    C_X = np.diag([np.radians(0.01)] * 3 + [0.2] * 3) ** 2
    pose_sigma = np.array([np.radians(0.01)] * 3 + [0.05] * 3)
    errors = point_errors(q, T_be, scene.X, scene.camera, corner_sigma_px=sigma_px,
                          X_covariance=C_X, view_covariances=[np.diag(pose_sigma**2)] * 3)
    rng = np.random.default_rng(6)
    sums = []
    for _ in range(300):
        d = rng.multivariate_normal(np.zeros(6), C_X)
        X = scene.X.copy()
        X[:3, :3] = matrix_from_rotvec(d[:3]) @ scene.X[:3, :3]
        X[:3, 3] += d[3:]
        views = []
        for T in T_be:
            e = rng.normal(0, pose_sigma)
            V = T.copy()
            V[:3, :3] = matrix_from_rotvec(e[:3]) @ T[:3, :3]
            V[:3, 3] += e[3:]
            views.append(V)
        noisy = [v + rng.normal(0, sigma_px, v.shape) for v in q]
        rms = triangulate(noisy, [V @ X for V in views], scene.camera).reprojection_rms_px
        sums.append(len(T_be) * rms**2)
    observed = np.mean(sums, axis=0)
    # 300 trials of a sum of a few squared Gaussians: about +-10% per point (1 sigma).
    assert np.median(observed / errors.residual_sq_px2) == pytest.approx(1.0, abs=0.1)
    # Without the shared sources, only the corners' 2V - 3 degrees of freedom remain.
    alone = point_errors(q, T_be, scene.X, scene.camera, corner_sigma_px=sigma_px)
    np.testing.assert_allclose(alone.residual_sq_px2, 3 * sigma_px**2, rtol=1e-9)


def test_a_distance_between_points_takes_their_correlation(triple):
    """A shared source (X) moves neighbouring corners alike: the variance of their distance
    (covariance_of) is far below the sum of their own variances, and matches Monte Carlo."""
    scene, T_be, q = triple
    C = np.diag([np.radians(0.01)] * 3 + [0.2] * 3) ** 2
    errors = point_errors(q, T_be, scene.X, scene.camera, corner_sigma_px=0.0,
                          X_covariance=C)
    p = _points(scene, q, T_be)
    u = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    w = np.zeros((1, len(p), 3))
    w[0, 1], w[0, 0] = u, -u
    predicted = errors.covariance_of(w)[0, 0]
    cov = errors.covariances
    assert predicted < 0.1 * (u @ cov[0] @ u + u @ cov[1] @ u)
    rng = np.random.default_rng(7)
    lengths = []
    for _ in range(300):
        d = rng.multivariate_normal(np.zeros(6), C)
        X = scene.X.copy()
        X[:3, :3] = matrix_from_rotvec(d[:3]) @ scene.X[:3, :3]
        X[:3, 3] += d[3:]
        pts = _points(scene, q, T_be, X)
        lengths.append(np.linalg.norm(pts[1] - pts[0]))
    assert np.var(lengths) / predicted == pytest.approx(1.0, abs=0.25)


def test_a_heads_parameters_move_every_view_with_x(triple):
    """X with a calibrated head's parameters: one source that moves every view through the
    chain and X together, correlated. Against central differences of the points triangulated
    with the chain perturbed and X perturbed, with a full (6 + 2) covariance."""
    from mmv.calibration.geometry import rotvec_from_matrix
    from mmv.calibration.kinematics import head_chain, perturbed

    scene, _, _ = triple
    chain = head_chain([2.0, 0.3, 1.0005, 1.0, 0.0, 0.0])
    readings = [(yaw, pitch) for pitch, yaw in ANGLES_DEG]
    T_be = [chain.T_base_end(r) for r in readings]
    q = [scene.corners_px(T) for T in T_be]  # seen through this head
    params, steps = ["pitch.point_v_mm", "yaw.scale"], [1e-3, 1e-6]

    def views(offsets):
        c = perturbed(chain, offsets)
        return [c.T_base_end(r) for r in readings]

    twists = []
    for r in readings:
        G = np.zeros((6, 2))
        for i, (p, h) in enumerate(zip(params, steps)):
            T1 = perturbed(chain, {p: h}).T_base_end(r)
            T2 = perturbed(chain, {p: -h}).T_base_end(r)
            G[:3, i] = rotvec_from_matrix(T1[:3, :3] @ T2[:3, :3].T) / (2 * h)
            G[3:, i] = (T1[:3, 3] - T2[:3, 3]) / (2 * h)
        twists.append(G)
    rng = np.random.default_rng(5)
    A = rng.normal(size=(8, 8)) * np.array([np.radians(0.02)] * 3 + [0.2] * 3 +
                                           [0.3, 2e-4])[:, None]
    C = A @ A.T
    analytic = point_covariances(q, T_be, scene.X, scene.camera, corner_sigma_px=0.0,
                                 X_head_covariance=C, head_view_twists=twists)
    D = np.zeros((q[0].shape[0], 3, 8))
    for k in range(8):
        shifted = []
        for sign in (1.0, -1.0):
            X = scene.X.copy()
            offsets = {}
            if k < 3:
                d = np.zeros(3)
                d[k] = sign * 1e-6
                X[:3, :3] = matrix_from_rotvec(d) @ X[:3, :3]
            elif k < 6:
                X[k - 3, 3] += sign * 1e-3
            else:
                offsets = {params[k - 6]: sign * steps[k - 6]}
            shifted.append(triangulate(q, [T @ X for T in views(offsets)],
                                       scene.camera).points_base_mm)
        h = [1e-6] * 3 + [1e-3] * 3 + steps
        D[:, :, k] = (shifted[0] - shifted[1]) / (2 * h[k])
    reference = D @ C @ np.transpose(D, (0, 2, 1))
    gap = np.linalg.norm(analytic - reference, axis=(1, 2)) / \
        np.linalg.norm(reference, axis=(1, 2))
    assert gap.max() < NOISE_FREE_TOLERANCE
    # Without the head's part it is X's alone: the head's columns matter.
    alone = point_covariances(q, T_be, scene.X, scene.camera, corner_sigma_px=0.0,
                              X_covariance=C[:6, :6])
    assert np.linalg.norm(alone - reference) > 0.1 * np.linalg.norm(reference)
