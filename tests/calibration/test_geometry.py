import numpy as np
import pytest

from mmv.calibration.geometry import (
    T_base_end_from_angles,
    axis_angle_from_matrix,
    homogeneous,
    invert,
    matrix_from_rotvec,
    project_to_so3,
    rot_x,
    rot_y,
    rot_z,
    rotation_error_rad,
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
