"""Quality metrics of a triangulated checkerboard: in-plane M and out-of-plane D.

docs/method.md, "Measuring with the calibration" (paper sec. 4, Table 2). Corner order and frames:
``docs/conventions.md`` (row-major, index ``r * columns + c``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.errors import GeometryError, InputError

# Several times the out-of-plane scatter the paper reports with its method (D_mean 0.35-0.44 mm),
# so that only points clearly off the board fall out of the RANSAC consensus.
DEFAULT_RANSAC_THRESHOLD_MM = 1.0
# RANSAC tries every triple of points when that costs at most this many point-plane
# distances (a 9x6 board's 54 corners: 1.3 million, about 10 ms); beyond, n_iterations
# random triples.
EXHAUSTIVE_RANSAC_DISTANCES = 4_000_000

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BoardMetrics:
    """The paper's M and D of one triangulated board, with the per-corner values behind them.

    Attributes
    ----------
    M_max_mm, M_mean_mm : float, mm
        Largest and mean ``M_i`` over the corners that have one.
    D_max_mm, D_mean_mm : float, mm
        Largest and mean absolute distance to the total-least-squares plane.
    M_mm : (N,) float, mm
        ``M_i`` per corner, row-major; NaN for a missing corner or one with no present
        neighbour.
    plane_distance_mm : (N,) float, mm
        Signed distance of each corner to the plane along ``plane_normal``; NaN if missing.
    plane_normal : (3,) float, unit, frame of the points
    plane_point_mm : (3,) float, mm, frame of the points
        The centroid of the present corners, which lies on the plane.
    """

    M_max_mm: float
    M_mean_mm: float
    D_max_mm: float
    D_mean_mm: float
    M_mm: Array
    plane_distance_mm: Array
    plane_normal: Array
    plane_point_mm: Array


@dataclass(frozen=True)
class RansacPlane:
    """A plane found robustly by RANSAC, refitted by total least squares on its inliers.

    Attributes
    ----------
    normal : (3,) float, unit, frame of the points
    point_mm : (3,) float, mm
        Centroid of the inliers, on the plane.
    inliers : (N,) bool
        The points within the threshold of the best three-point plane; False for NaN points.
    distance_mm : (N,) float, mm
        Signed distance of every point to the refitted plane; NaN for NaN points.
    """

    normal: Array
    point_mm: Array
    inliers: NDArray[np.bool_]
    distance_mm: Array


def _as_points(points_mm: ArrayLike) -> Array:
    p = np.asarray(points_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must be (N, 3), got shape {p.shape}")
    if np.any(np.isinf(p)):
        raise InputError("points hold infinite coordinates")
    return p


def _oriented(normal: Array) -> Array:
    """The normal with its largest component positive, so the sign is reproducible."""
    return normal if normal[np.argmax(np.abs(normal))] > 0 else -normal


def fit_plane_tls(points_mm: ArrayLike) -> tuple[Array, Array]:
    """Total-least-squares plane: the one minimising the sum of squared orthogonal distances.

    docs/method.md, "Measuring" (the plane D): the normal is the right singular vector of the
    centred points with the smallest singular value.

    Parameters
    ----------
    points_mm : (N, 3) float, mm
        Finite points, N >= 3, not all on one line.

    Returns
    -------
    normal : (3,) float, unit
        Oriented so that its largest component is positive.
    centroid_mm : (3,) float, mm
        Mean of the points, a point of the plane.
    """
    p = _as_points(points_mm)
    if np.any(np.isnan(p)):
        raise InputError("fit_plane_tls needs finite points: drop the NaN rows first")
    if p.shape[0] < 3:
        raise GeometryError(f"a plane needs at least three points, got {p.shape[0]}")
    centroid = p.mean(axis=0)
    _, sv, Vt = np.linalg.svd(p - centroid, full_matrices=False)
    # A line has a second singular value at rounding level relative to its extent.
    if sv[1] <= 1e-9 * sv[0]:
        raise GeometryError("the points lie on one line: no unique plane; use a 2-D grid")
    return _oriented(Vt[2]), centroid


def fit_plane_ransac(
    points_mm: ArrayLike,
    threshold_mm: float,
    *,
    n_iterations: int = 1000,
    seed: int = 0,
) -> RansacPlane:
    """Robust plane by RANSAC (Open3D's ``segment_plane`` rule), reported beside the TLS plane.

    The inliers are the points closer than ``threshold_mm`` to the best plane through three
    of them: the one with the most inliers, the smallest RMS inlier distance among equals
    (Open3D's ``PointCloud.segment_plane`` rule). Every triple is tried when that is cheap
    (``EXHAUSTIVE_RANSAC_DISTANCES``; a board's corners), so the consensus found is the
    largest there is; otherwise ``n_iterations`` random ones. The plane returned is the
    total-least-squares fit to the inliers (:func:`fit_plane_tls`), so on clean data it is
    the TLS plane itself. docs/method.md's D uses TLS on all corners; this one only shows what the
    outliers do.

    Parameters
    ----------
    points_mm : (N, 3) float, mm
        NaN rows are ignored.
    threshold_mm : float, mm
        Inlier distance for RANSAC.
    n_iterations : int
        Random trials, when there are too many triples to try them all.
    seed : int
        Seeds the random trials, so the result is reproducible.

    Returns
    -------
    RansacPlane
    """
    p = _as_points(points_mm)
    if not (np.isfinite(threshold_mm) and threshold_mm > 0):
        raise InputError(f"threshold_mm must be positive, got {threshold_mm}")
    if n_iterations < 1:
        raise InputError(f"n_iterations must be at least 1, got {n_iterations}")
    present = np.flatnonzero(~np.isnan(p).any(axis=1))
    if present.size < 3:
        raise GeometryError(f"a plane needs at least three points, got {present.size}")
    q = p[present]
    distance = _best_three_point_plane(q, _ransac_triples(len(q), n_iterations, seed),
                                       float(threshold_mm))
    inliers = np.zeros(p.shape[0], dtype=bool)
    inliers[present[distance < threshold_mm]] = True
    normal, point = fit_plane_tls(p[inliers])
    return RansacPlane(normal, point, inliers, (p - point) @ normal)


def _ransac_triples(n: int, n_iterations: int, seed: int) -> NDArray[np.int64]:
    """(T, 3) point indices: every triple of n points if cheap enough, else random ones."""
    if n * (n - 1) * (n - 2) // 6 * n <= EXHAUSTIVE_RANSAC_DISTANCES:
        return _all_triples(n)
    rng = np.random.default_rng(seed)
    triples = rng.integers(0, n, (n_iterations, 3))
    while True:
        twice = (triples[:, 0] == triples[:, 1]) | (triples[:, 1] == triples[:, 2]) | \
            (triples[:, 0] == triples[:, 2])
        if not twice.any():
            return triples
        triples[twice] = rng.integers(0, n, (int(twice.sum()), 3))


@functools.lru_cache(maxsize=8)
def _all_triples(n: int) -> NDArray[np.int64]:
    """(n choose 3, 3) every triple i < j < k of n indices, in order; read-only, cached."""
    i, j, k = np.meshgrid(*[np.arange(n)] * 3, indexing="ij")
    keep = (i < j) & (j < k)
    triples = np.stack([i[keep], j[keep], k[keep]], axis=1)
    triples.flags.writeable = False
    return triples


def _best_three_point_plane(q: Array, triples: NDArray[np.int64], threshold_mm: float,
                            chunk: int = 4096) -> Array:
    """(N,) distances of the points q to the best plane through a triple of them (NaN if
    every triple is degenerate): most inliers (distance < threshold), then the smallest RMS
    inlier distance, then the first."""
    scale = np.ptp(q, axis=0).max()
    best_key, best_d = (-1, 0.0), np.full(len(q), np.nan)
    for start in range(0, len(triples), chunk):
        t = triples[start:start + chunk]
        a, b, c = q[t[:, 0]], q[t[:, 1]], q[t[:, 2]]
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal, axis=1)
        # Three points on a line (to rounding) span no plane.
        ok = length > 1e-12 * scale * scale
        if not ok.any():
            continue
        normal = normal[ok] / length[ok, None]
        d = np.abs(q @ normal.T - np.sum(normal * a[ok], axis=1))  # (N, T')
        inside = d < threshold_mm
        count = inside.sum(axis=0)
        # The first of the largest counts, then of the smallest RMS among them.
        top = np.flatnonzero(count == count.max())
        d_top = np.where(inside[:, top], d[:, top], 0.0)
        rms = np.sqrt((d_top * d_top).sum(axis=0) / max(int(count[top[0]]), 1))
        i = top[np.argmin(rms)]
        key = (int(count[i]), -float(rms.min()))
        if key > best_key:
            best_key, best_d = key, d[:, i]
    return best_d


def board_metrics(
    points_mm: ArrayLike, inner_corners: tuple[int, int], square_mm: float
) -> BoardMetrics:
    """The paper's M and D of one triangulated board (docs/method.md, "Measuring"; paper Table 2).

    ``M_i = max_j | |P_i - P_j| - s |`` over the grid neighbours j of corner i (up, down, left,
    right, those present); M_max and M_mean over the corners. The plane D is the
    total-least-squares plane of all present corners; D_max and D_mean are the largest and mean
    absolute point-to-plane distances.

    Missing corners (NaN rows) are left out: they count neither as a corner nor as a
    neighbour, and take no part in the plane.

    Parameters
    ----------
    points_mm : (N, 3) float, mm, any frame (``base`` for a measurement)
        Corners in row-major board order, ``N = columns * rows``; NaN rows mark missing ones.
    inner_corners : (columns, rows)
        As ``board.inner_corners``.
    square_mm : float, mm
        Square size s.

    Returns
    -------
    BoardMetrics
    """
    p = _as_points(points_mm)
    cols, rows = (int(n) for n in inner_corners)
    if cols < 2 or rows < 2:
        raise InputError(f"inner_corners must be at least (2, 2), got {tuple(inner_corners)}")
    if p.shape[0] != cols * rows:
        raise InputError(
            f"points has {p.shape[0]} rows but inner_corners {cols} x {rows} needs {cols * rows}"
        )
    if not (np.isfinite(square_mm) and square_mm > 0):
        raise InputError(f"square_mm must be positive, got {square_mm}")

    grid = p.reshape(rows, cols, 3)
    dev_right = np.abs(np.linalg.norm(grid[:, 1:] - grid[:, :-1], axis=2) - square_mm)
    dev_down = np.abs(np.linalg.norm(grid[1:] - grid[:-1], axis=2) - square_mm)
    # fmax skips NaN, so a missing neighbour simply drops out of the max.
    M = np.full((rows, cols), np.nan)
    M[:, :-1] = np.fmax(M[:, :-1], dev_right)
    M[:, 1:] = np.fmax(M[:, 1:], dev_right)
    M[:-1] = np.fmax(M[:-1], dev_down)
    M[1:] = np.fmax(M[1:], dev_down)
    M_flat = M.ravel()
    if np.all(np.isnan(M_flat)):
        raise GeometryError("no two neighbouring corners are present: M is undefined")

    present = ~np.isnan(p).any(axis=1)
    normal, centroid = fit_plane_tls(p[present])
    dist_mm = (p - centroid) @ normal
    abs_d = np.abs(dist_mm[present])
    return BoardMetrics(
        M_max_mm=float(np.nanmax(M_flat)),
        M_mean_mm=float(np.nanmean(M_flat)),
        D_max_mm=float(abs_d.max()),
        D_mean_mm=float(abs_d.mean()),
        M_mm=M_flat,
        plane_distance_mm=dist_mm,
        plane_normal=normal,
        plane_point_mm=centroid,
    )
