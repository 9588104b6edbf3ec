"""M and D on hand-built grids with known answers, and the robust plane beside TLS."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from mmv.calibration.geometry import homogeneous, matrix_from_rotvec, transform_points
from mmv.calibration.metrics import board_metrics, fit_plane_ransac, fit_plane_tls
from mmv.errors import GeometryError, InputError

S_MM = 30.0
# An arbitrary board pose ~0.7 m away, so that nothing relies on the board lying in z = 0.
T_BASE_BOARD = homogeneous(matrix_from_rotvec([0.3, -0.2, 0.1]), [12.0, -40.0, 700.0])


def grid_board(cols, rows):
    """(cols * rows, 3) mm, ``board`` frame, row-major (docs/conventions.md)."""
    return np.array([[c * S_MM, r * S_MM, 0.0] for r in range(rows) for c in range(cols)])


def in_base(p_board):
    return transform_points(T_BASE_BOARD, p_board)


def test_perfect_grid_gives_zeros():
    m = board_metrics(in_base(grid_board(6, 6)), (6, 6), S_MM)
    for value in (m.M_max_mm, m.M_mean_mm, m.D_max_mm, m.D_mean_mm):
        assert abs(value) < 1e-12
    np.testing.assert_allclose(np.abs(m.plane_normal @ T_BASE_BOARD[:3, 2]), 1.0, atol=1e-12)


def test_in_plane_displacement_gives_known_M():
    d_mm = 0.8
    cols, rows, r0, c0 = 6, 6, 2, 3
    p = grid_board(cols, rows)
    p[r0 * cols + c0, 0] += d_mm
    m = board_metrics(in_base(p), (cols, rows), S_MM)
    # Left/right of the moved corner stretch by d; up/down become sqrt(s^2 + d^2).
    diagonal_mm = np.hypot(S_MM, d_mm) - S_MM
    expected = np.zeros((rows, cols))
    expected[r0, c0] = expected[r0, c0 - 1] = expected[r0, c0 + 1] = d_mm
    expected[r0 - 1, c0] = expected[r0 + 1, c0] = diagonal_mm
    np.testing.assert_allclose(m.M_mm, expected.ravel(), atol=1e-9)
    assert m.M_max_mm == pytest.approx(d_mm, abs=1e-9)
    assert m.M_mean_mm == pytest.approx((3 * d_mm + 2 * diagonal_mm) / 36, abs=1e-9)
    assert m.D_max_mm < 1e-9


def test_out_of_plane_centre_corner_gives_known_D():
    """5 x 5 grid, centre corner lifted by h: the centre is the grid's centroid in x and y, so
    the TLS plane stays parallel to the board at height h / N; the lifted corner is
    h (N - 1) / N from it, the others h / N."""
    h_mm, n = 1.5, 25
    p = grid_board(5, 5)
    p[12, 2] += h_mm
    m = board_metrics(in_base(p), (5, 5), S_MM)
    assert m.D_max_mm == pytest.approx(h_mm * (n - 1) / n, abs=1e-9)
    assert m.D_mean_mm == pytest.approx(2 * h_mm * (n - 1) / n**2, abs=1e-9)
    lifted_mm = np.hypot(S_MM, h_mm) - S_MM
    assert m.M_max_mm == pytest.approx(lifted_mm, abs=1e-9)
    assert m.M_mean_mm == pytest.approx(5 * lifted_mm / n, abs=1e-9)


def test_out_of_plane_corner_matches_scipy_plane_fit():
    """Off-centre corner lifted: the plane tilts. Checked against scipy minimising the summed
    squared orthogonal distances over (normal as two angles, offset)."""
    p = grid_board(6, 6)
    p[7, 2] += 2.0
    p = in_base(p)
    m = board_metrics(p, (6, 6), S_MM)

    def unit(a):
        return np.array([np.sin(a[0]) * np.cos(a[1]), np.sin(a[0]) * np.sin(a[1]), np.cos(a[0])])

    def cost(a):
        return np.sum((p @ unit(a) - a[2]) ** 2)

    n0 = T_BASE_BOARD[:3, 2]
    a0 = [np.arccos(n0[2]), np.arctan2(n0[1], n0[0]), p.mean(axis=0) @ n0]
    fit = minimize(
        cost, a0, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 20000}
    )
    d_ref = np.abs(p @ unit(fit.x) - fit.x[2])
    assert m.D_max_mm == pytest.approx(d_ref.max(), abs=1e-6)
    assert m.D_mean_mm == pytest.approx(d_ref.mean(), abs=1e-6)
    assert m.D_max_mm < 2.0


def test_missing_corners_are_left_out():
    cols, rows = 6, 6
    p = grid_board(cols, rows)
    p[7, 0] += 0.5
    p_missing = p.copy()
    p_missing[8] = np.nan
    m = board_metrics(in_base(p_missing), (cols, rows), S_MM)
    assert np.isnan(m.M_mm[8]) and np.isnan(m.plane_distance_mm[8])
    # Corner 7 keeps its left neighbour (stretched by 0.5) and up/down; its right one is gone.
    assert m.M_mm[7] == pytest.approx(0.5, abs=1e-9)
    assert m.M_mm[9] == pytest.approx(0.0, abs=1e-9)
    assert m.M_max_mm == pytest.approx(0.5, abs=1e-9)
    assert np.isfinite(m.M_mean_mm) and np.isfinite(m.D_mean_mm)
    assert m.D_max_mm < 1e-9


def test_corner_with_no_present_neighbour_has_no_M():
    p = grid_board(3, 3)
    p[[1, 3, 5, 7]] = np.nan  # the corners keep only diagonal company
    with pytest.raises(GeometryError, match="no two neighbouring corners"):
        board_metrics(p, (3, 3), S_MM)


def test_ransac_plane_equals_tls_on_a_clean_grid():
    p = in_base(grid_board(6, 6))
    normal, centroid = fit_plane_tls(p)
    robust = fit_plane_ransac(p, threshold_mm=0.5, seed=3)
    assert robust.inliers.all()
    np.testing.assert_allclose(robust.normal, normal, atol=1e-12)
    np.testing.assert_allclose(robust.point_mm, centroid, atol=1e-9)


def test_ransac_ignores_a_gross_outlier_that_tilts_tls():
    p_clean = in_base(grid_board(6, 6))
    p = p_clean.copy()
    p[7] += 40.0 * T_BASE_BOARD[:3, 2]
    robust = fit_plane_ransac(p, threshold_mm=0.5, seed=3)
    assert not robust.inliers[7] and robust.inliers.sum() == 35
    np.testing.assert_allclose(robust.normal, fit_plane_tls(p_clean)[0], atol=1e-12)
    assert robust.distance_mm[7] == pytest.approx(40.0, abs=1e-9)
    assert board_metrics(p, (6, 6), S_MM).D_max_mm > 10.0


def test_ransac_skips_nan_and_is_reproducible():
    p = in_base(grid_board(6, 6))
    p[0] = np.nan
    p[20] += 25.0 * T_BASE_BOARD[:3, 2]
    a = fit_plane_ransac(p, threshold_mm=0.5, seed=11)
    b = fit_plane_ransac(p, threshold_mm=0.5, seed=11)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    assert not a.inliers[0] and np.isnan(a.distance_mm[0]) and not a.inliers[20]


def _noisy_board(rng, noise_mm, outliers, offsets_mm):
    p = grid_board(6, 6)
    p[:, 2] += rng.normal(0.0, noise_mm, len(p))
    out = rng.choice(len(p), outliers, replace=False)
    p[out, 2] += rng.choice([-1.0, 1.0], outliers) * rng.uniform(*offsets_mm, outliers)
    return in_base(p)


def _open3d_inliers(p, threshold_mm, seed):
    o3d = pytest.importorskip("open3d")

    o3d.utility.random.seed(seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    _, idx = cloud.segment_plane(distance_threshold=threshold_mm, ransac_n=3,
                                 num_iterations=1000)
    inliers = np.zeros(len(p), bool)
    inliers[np.asarray(idx, int)] = True
    return inliers


def test_ransac_finds_open3ds_consensus():
    # Open3D's segment_plane, which the numpy RANSAC replaced, is the reference: where the
    # outliers stand clear of the board both find the same inliers, so the same plane.
    rng = np.random.default_rng(21)
    for trial in range(20):
        p = _noisy_board(rng, 0.05, int(rng.integers(0, 6)), (3.0, 40.0))
        ours = fit_plane_ransac(p, threshold_mm=1.0, seed=trial)
        theirs = _open3d_inliers(p, 1.0, trial)
        np.testing.assert_array_equal(ours.inliers, theirs)
        np.testing.assert_allclose(ours.normal, fit_plane_tls(p[theirs])[0], atol=1e-12)


def test_ransac_consensus_is_never_smaller_than_open3ds():
    # Noise near the threshold: Open3D's 1000 random triples can miss the largest consensus;
    # trying every triple cannot.
    rng = np.random.default_rng(22)
    for trial in range(20):
        p = _noisy_board(rng, 0.4, int(rng.integers(0, 6)), (1.0, 10.0))
        ours = fit_plane_ransac(p, threshold_mm=1.0, seed=trial)
        assert ours.inliers.sum() >= _open3d_inliers(p, 1.0, trial).sum()


def test_ransac_samples_a_large_cloud():
    # Too many points to try every triple: seeded random triples, still the plane's inliers.
    rng = np.random.default_rng(23)
    p = np.column_stack([rng.uniform(0, 300, (400, 2)), rng.normal(0, 0.05, 400)])
    p[:30, 2] += rng.uniform(5.0, 50.0, 30)
    p = in_base(p)
    a = fit_plane_ransac(p, threshold_mm=0.5, seed=4)
    np.testing.assert_array_equal(a.inliers, np.arange(400) >= 30)
    np.testing.assert_array_equal(a.inliers, fit_plane_ransac(p, threshold_mm=0.5, seed=4).inliers)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((grid_board(6, 6)[:, :2], (6, 6), S_MM), r"points must be \(N, 3\)"),
        ((grid_board(6, 6), (6, 5), S_MM), "36 rows but inner_corners 6 x 5 needs 30"),
        ((grid_board(6, 1), (6, 1), S_MM), r"at least \(2, 2\)"),
        ((grid_board(6, 6), (6, 6), 0.0), "square_mm must be positive"),
        ((np.full((4, 3), np.inf), (2, 2), S_MM), "infinite"),
    ],
)
def test_board_metrics_bad_inputs(args, match):
    with pytest.raises(InputError, match=match):
        board_metrics(*args)


def test_plane_fit_bad_inputs():
    with pytest.raises(GeometryError, match="at least three points, got 2"):
        fit_plane_tls(grid_board(2, 1))
    with pytest.raises(GeometryError, match="on one line"):
        fit_plane_tls(grid_board(5, 1))
    with pytest.raises(InputError, match="drop the NaN rows"):
        fit_plane_tls(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="threshold_mm must be positive"):
        fit_plane_ransac(grid_board(3, 3), threshold_mm=-1.0)
    with pytest.raises(GeometryError, match="at least three points, got 0"):
        fit_plane_ransac(np.full((4, 3), np.nan), threshold_mm=1.0)
