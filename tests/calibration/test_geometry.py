import numpy as np
import pytest

from mmv.calibration.geometry import (
    T_base_end_from_angles,
    axis_angle_from_matrix,
    cross,
    homogeneous,
    invert,
    left_jacobian,
    matmul3,
    matrix_from_rotvec,
    project_to_so3,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
    rotation_angles,
    rotation_error_rad,
    rotations_from_angles,
    rotvec_from_matrix,
    rotvec_of,
    transform_points,
)


def test_kinematics_is_yaw_after_pitch():
    p, y = np.radians(12.0), np.radians(-7.0)
    T = T_base_end_from_angles(p, y)
    np.testing.assert_allclose(T[:3, :3], rot_y(y) @ rot_x(p), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], 0.0)
    # Positive pitch turns +y towards +z (right-hand rule about x).
    np.testing.assert_allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_z(0.7), matrix_from_rotvec([0, 0, 0.7]), atol=1e-15)


def test_invert_and_apply_chain():
    rng = np.random.default_rng(3)
    T_a_b = homogeneous(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3) * 100)
    p_b = rng.normal(size=(5, 3))
    np.testing.assert_allclose(transform_points(invert(T_a_b), transform_points(T_a_b, p_b)), p_b,
                               atol=1e-12)
    np.testing.assert_allclose(T_a_b @ invert(T_a_b), np.eye(4), atol=1e-12)


def test_project_to_so3_is_a_rotation_and_fixes_rotations():
    rng = np.random.default_rng(4)
    R = matrix_from_rotvec([0.3, -0.2, 1.0])
    np.testing.assert_allclose(project_to_so3(R), R, atol=1e-14)
    Q = project_to_so3(R + 0.05 * rng.normal(size=(3, 3)))
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
    assert np.linalg.det(Q) == pytest.approx(1.0)
    assert np.linalg.det(project_to_so3(-np.eye(3))) == pytest.approx(1.0)


@pytest.mark.parametrize("angle", [1e-6, 0.3, np.pi - 1e-4])
def test_axis_angle_round_trip(angle):
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    k, a = axis_angle_from_matrix(matrix_from_rotvec(axis * angle))
    assert a == pytest.approx(angle, abs=1e-12)
    np.testing.assert_allclose(k, axis, atol=1e-8)
    assert rotation_error_rad(np.eye(3), matrix_from_rotvec(axis * angle)) == \
        pytest.approx(angle, abs=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 9e-4, 1.1e-3, 1.0, 3.0, np.pi - 1e-9])
def test_rotations_are_scipys(angle):
    # scipy is the independent reference (numpy spares mmv measure and simulate its import).
    from scipy.spatial.transform import Rotation

    axes = np.random.default_rng(5).normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = Rotation.from_rotvec(axes * angle).as_matrix().reshape(20, 10, 3, 3)
    np.testing.assert_allclose(matrix_from_rotvec(axes * angle).reshape(20, 10, 3, 3), R,
                               rtol=0, atol=1e-15)
    assert matrix_from_rotvec(axes[0] * angle).shape == (3, 3)
    got = rotvec_from_matrix(R)
    assert got.shape == (20, 10, 3)
    np.testing.assert_allclose(got.reshape(-1, 3), axes * angle, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got.reshape(-1, 3),
                               Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec(),
                               rtol=0, atol=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 4e-6, 1e-4, 2e-3, 1.0, 2.0, 2.2, 3.0])
def test_one_rotation_vector_keeps_its_digits_at_small_angles(angle):
    # OpenCV's Rodrigues returns 0 below about 5e-6 rad and is 2e-8 off at 1e-4: a station
    # correction that small must survive the refinement's re-referencing.
    axes = np.random.default_rng(6).normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # Relative to the angle to round-off; beyond 120 degrees (Rodrigues), 1e-12.
    atol = 2e-15 * angle if angle < 2 else 1e-12
    for axis in axes:
        got = rotvec_of(matrix_from_rotvec(axis * angle))
        np.testing.assert_allclose(got, axis * angle, rtol=0, atol=atol)


def test_rotations_from_angles_is_the_product_per_station():
    rng = np.random.default_rng(11)
    pitch, yaw = rng.uniform(-np.pi, np.pi, (2, 7, 3))
    R = rotations_from_angles(pitch, yaw)
    assert R.shape == (7, 3, 3, 3)
    for idx in np.ndindex(7, 3):
        np.testing.assert_allclose(R[idx], rot_y(yaw[idx]) @ rot_x(pitch[idx]), rtol=0,
                                   atol=1e-15)
    np.testing.assert_allclose(rotations_from_angles(0.3, -0.2), rot_y(-0.2) @ rot_x(0.3),
                               rtol=0, atol=1e-15)


def test_cross_and_matmul3_are_numpys():
    rng = np.random.default_rng(12)
    a, b = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 1, 3))
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), rtol=0, atol=1e-12)
    A, B = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 3, 3))
    np.testing.assert_allclose(matmul3(A, B), A @ B, rtol=0, atol=1e-12)
    np.testing.assert_allclose(matmul3(A, B[0]), A @ B[0], rtol=0, atol=1e-12)


def _left_jacobian_one(phi):
    """The left Jacobian of one rotation vector, as its closed form reads."""
    theta = float(np.linalg.norm(phi))
    P = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if theta < 1e-8:
        return np.eye(3) + 0.5 * P
    return (np.eye(3) + (1 - np.cos(theta)) / theta**2 * P
            + (theta - np.sin(theta)) / theta**3 * P @ P)


def test_left_jacobian_of_a_stack_is_each_ones():
    rng = np.random.default_rng(13)
    phi = rng.normal(size=(9, 3)) * np.array([1e-10, 1e-4, 0.5, 1, 2, 3, 1e-9, 0.1, 3.1])[:, None]
    J = left_jacobian(phi)
    assert J.shape == (9, 3, 3)
    for p, Jp in zip(phi, J):
        np.testing.assert_allclose(Jp, _left_jacobian_one(p), rtol=0, atol=1e-12)
        np.testing.assert_allclose(left_jacobian(p), _left_jacobian_one(p), rtol=0, atol=1e-12)
    # Exp(phi + d) ~= Exp(J_l d) Exp(phi).
    d = 1e-7 * rng.normal(size=3)
    np.testing.assert_allclose(matrix_from_rotvec(phi[4] + d),
                               matrix_from_rotvec(J[4] @ d) @ matrix_from_rotvec(phi[4]),
                               atol=1e-12)


def test_rotvec_from_matrix_of_a_stack_is_each_ones():
    rng = np.random.default_rng(14)
    v = rng.normal(size=(30, 3))
    v *= rng.uniform(0, np.pi, 30)[:, None] / np.linalg.norm(v, axis=1)[:, None]
    R = matrix_from_rotvec(v)
    # Every branch of the quaternion: a stack whose rotations take different ones.
    np.testing.assert_allclose(rotvec_from_matrix(R),
                               np.array([rotvec_from_matrix(Ri) for Ri in R]), rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(rotvec_from_matrix(R), v, atol=1e-9)
    # And the one-matrix conversion agrees, on both sides of its 120 degrees.
    np.testing.assert_allclose(np.array([rotvec_of(Ri) for Ri in R]), rotvec_from_matrix(R),
                               rtol=0, atol=1e-12)


def test_rotation_angles_of_a_stack_are_each_ones():
    rng = np.random.default_rng(15)
    v = rng.normal(size=(4, 5, 3))
    R = matrix_from_rotvec(v)
    angles = rotation_angles(R)
    assert angles.shape == (4, 5)
    for idx in np.ndindex(4, 5):
        assert angles[idx] == pytest.approx(rotation_angle(R[idx]), abs=1e-12)
    assert rotation_angles(np.zeros((0, 3, 3))).shape == (0,)


@pytest.mark.parametrize("angle", [1e-12, 1e-6, 1e-3, 0.5, 2.0, np.pi - 1e-6, np.pi - 1e-10])
def test_rotation_angles_are_exact_from_zero_to_pi(angle):
    """The atan2 of the angle's sine and cosine keeps its digits at every angle, near pi
    too, where ``R - R^T`` loses the axis."""
    rng = np.random.default_rng(16)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = matrix_from_rotvec(angle * axes)
    np.testing.assert_allclose(rotation_angles(R), angle, rtol=1e-13, atol=2e-15)


def test_matrix_from_quaternion_is_scipys():
    from scipy.spatial.transform import Rotation

    from mmv.calibration.geometry import matrix_from_quaternion_xyzw

    rng = np.random.default_rng(0)
    for q in rng.normal(size=(200, 4)):
        np.testing.assert_allclose(matrix_from_quaternion_xyzw(q),
                                   Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_the_product_of_exponentials_of_the_ideal_head_is_the_paper_kinematics():
    from mmv.calibration.geometry import T_base_end_from_joints

    for pitch, yaw in ((0.1, -0.3), (-0.25, 0.4), (0.0, 0.0)):
        T = T_base_end_from_joints([[0, 1, 0], [2, 0, 0]], [[0, 0, 0], [0, 0, 0]], [yaw, pitch])
        np.testing.assert_allclose(T, T_base_end_from_angles(pitch, yaw), atol=1e-15)


def test_a_joint_turns_about_its_own_axis_through_its_point():
    from mmv.calibration.geometry import T_base_end_from_joints

    # A quarter turn about e_z through (10, 0, 0): the origin goes to (10, -10, 0), and the
    # point on the axis stays.
    T = T_base_end_from_joints([[0, 0, 1]], [[10, 0, 0]], [np.pi / 2])
    np.testing.assert_allclose(T[:3, 3], [10, -10, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ [10, 0, 0] + T[:3, 3], [10, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T_base_end_from_joints([[0, 0, 1]], [[10, 0, 0]], [0.0]),
                               np.eye(4), atol=0)
