"""Scene points by calibrated motion stereo: image features matched along the epipolar
lines the calibration predicts, checked in a third view, triangulated from every view.

The views' poses are known (``T_base_cam_j = T_base_end_j X``, the platform's readings through
its head): that is what makes this motion stereo, and nothing of the motion is estimated
from the images. For a feature ``x_0`` of the first view (its undistorted normalised ray),
the points it may be lie on the ray ``lambda x_0``, ``lambda`` in the depth range; view j sees
them along the epipolar line ``E_j x_0`` (``E_j = [t_j]_x R_j``, ``(R_j, t_j)`` taking the
first camera's coordinates into view j's), between the images of the nearest and the farthest
depth. A feature of view j is a candidate when it lies within ``tolerance_px`` of that line
and its depth along the first ray is in range. Of the candidates, the one whose SIFT
descriptor is nearest is taken when it is clearly nearer than the second (Lowe's ratio) and
the first view's feature is its nearest candidate back (mutual).

A first-view feature matched in at least two other views is triangulated from the first
view and the first other view that matched it; each further view's feature must lie within
``tolerance_px`` of where that point projects, else the point is refused: a two-view match
that does not reproject into a third view is a wrong match. The points are then refined
from every view (:func:`mmv.calibration.triangulation.triangulate`).

Conventions: ``docs/conventions.md`` (pixel centres, frames, ``T_a_b``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mmv.calibration.camera import CameraModel, undistort_exact
from mmv.calibration.geometry import invert
from mmv.calibration.triangulation import project, triangulate
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

# SIFT's features per view at most: a 720x576 textured view gives 2000-4000; more only slow
# the matching.
MAX_FEATURES = 4000
# Lowe's ratio: the best candidate's descriptor distance at most this share of the second's.
RATIO = 0.8


@dataclass(frozen=True)
class Features:
    """One view's features: pixels ``xy`` (N, 2), OpenCV pixel centres, their SIFT
    descriptors (N, 128) and their undistorted normalised rays (N, 3), z = 1."""

    xy: Array
    descriptors: NDArray[np.float32]
    rays: Array

    def __len__(self) -> int:
        return len(self.xy)


def detect_features(image: NDArray[np.uint8], camera: CameraModel,
                    max_features: int = MAX_FEATURES) -> Features:
    """SIFT features of an 8-bit grey image, with their undistorted rays."""
    sift = cv2.SIFT.create(nfeatures=max_features)
    keypoints, descriptors = sift.detectAndCompute(image, None)
    if not keypoints:
        return Features(np.empty((0, 2)), np.empty((0, 128), np.float32), np.empty((0, 3)))
    xy = np.array([k.pt for k in keypoints], float)
    # SIFT gives a keypoint of several orientations once per orientation: one is the point.
    _, first = np.unique(np.round(xy, 3), axis=0, return_index=True)
    first = np.sort(first)
    xy, descriptors = xy[first], descriptors[first]
    rays = np.concatenate([undistort_exact(xy, camera), np.ones((len(xy), 1))], axis=1)
    return Features(xy, descriptors.astype(np.float32), rays)


def _descriptor_distances(a: NDArray[np.float32], b: NDArray[np.float32]) -> Array:
    """(Na, Nb) Euclidean distances between descriptors."""
    sq = (np.sum(a.astype(np.float64) ** 2, 1)[:, None] + np.sum(b.astype(np.float64) ** 2, 1)
          - 2.0 * (a @ b.T))
    return np.sqrt(np.clip(sq, 0.0, None))


def epipolar_matches(first: Features, other: Features, T_other_first: Array,
                     camera: CameraModel, depth_range_mm: tuple[float, float],
                     tolerance_px: float, ratio: float = RATIO) -> NDArray[np.intp]:
    """(N_first,) for each first-view feature the index of its match in ``other``, -1 for
    none (module docstring): on the epipolar line the pose predicts within
    ``tolerance_px``, at a depth in ``depth_range_mm`` along the first ray, nearest in
    descriptor by Lowe's ratio, and mutual.

    Only the other view's features near each epipolar segment (the images of the nearest and
    farthest depth, found through a k-d tree on the pixels) are tested, so the cost grows
    with the features and the segments' length, not with their product."""
    from scipy.spatial import cKDTree

    from mmv.calibration.camera import project as project_cam

    out = np.full(len(first), -1, np.intp)
    if len(first) == 0 or len(other) == 0:
        return out
    focal = float(np.sqrt(camera.K[0, 0] * camera.K[1, 1]))
    R, t = T_other_first[:3, :3], T_other_first[:3, 3]
    Rx = first.rays @ R.T  # (N0, 3) the first rays in the other camera's frame
    near_mm, far_mm = depth_range_mm
    ends = [Rx * z + t for z in (near_mm, far_mm)]
    ahead = (ends[0][:, 2] > 0) & (ends[1][:, 2] > 0)
    a = np.full((len(first), 2), np.nan)
    b = np.full((len(first), 2), np.nan)
    a[ahead] = project_cam(ends[0][ahead], camera)
    b[ahead] = project_cam(ends[1][ahead], camera)
    mid = (a + b) / 2
    # The segment's half length, and room for the lens's bend of it and the tolerance.
    reach = np.linalg.norm(a - b, axis=1) / 2 + 2 * tolerance_px
    usable = np.flatnonzero(ahead & np.isfinite(reach))
    if usable.size == 0:
        return out
    groups = cKDTree(other.xy).query_ball_point(mid[usable], reach[usable])
    sizes = np.fromiter((len(g) for g in groups), np.intp, len(groups))
    if sizes.sum() == 0:
        return out
    i0 = np.repeat(usable, sizes)
    i1 = np.fromiter((k for g in groups for k in g), np.intp, int(sizes.sum()))
    # Distance to the epipolar line l = t x (R x_0), in the normalised plane, as pixels.
    lines = np.cross(t[None, :], Rx[i0])
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.abs(np.sum(other.rays[i1] * lines, 1)) / \
            np.linalg.norm(lines[:, :2], axis=1) * focal
        # Depth along the first ray: x_1 x (lambda R x_0 + t) = 0.
        c = np.cross(other.rays[i1], Rx[i0])
        e = np.cross(other.rays[i1], t[None, :])
        depth = -np.sum(c * e, 1) / np.sum(c * c, 1)
    ok = (dist <= tolerance_px) & (depth >= near_mm) & (depth <= far_mm)
    i0, i1 = i0[ok], i1[ok]
    if i0.size == 0:
        return out
    d = np.linalg.norm(first.descriptors[i0] - other.descriptors[i1], axis=1)
    # Per first feature, its best and second candidates; per other feature, its best first.
    best0, second0 = _best_two(i0, d, len(first))
    best1, _ = _best_two(i1, d, len(other))
    has = best0 >= 0
    rows = np.flatnonzero(has)
    pair = best0[rows]  # index into the candidate pairs
    j = i1[pair]
    ratio_ok = d[pair] <= ratio * second0[rows]
    mutual = i0[best1[j]] == rows
    keep = ratio_ok & mutual
    out[rows[keep]] = j[keep]
    return out


def _best_two(key: NDArray[np.intp], d: Array, n: int) -> tuple[NDArray[np.intp], Array]:
    """Per key value 0..n-1: the index (into ``d``) of its smallest ``d`` (-1: none), and
    its second smallest ``d`` (inf: none)."""
    order = np.lexsort((d, key))
    k, dd = key[order], d[order]
    first = np.ones(len(k), bool)
    first[1:] = k[1:] != k[:-1]
    best = np.full(n, -1, np.intp)
    best[k[first]] = order[first]
    second = np.full(n, np.inf)
    following = np.flatnonzero(first) + 1
    valid = following < len(k)
    following = following[valid]
    same = k[following] == k[following - 1]
    second[k[following[same]]] = dd[following[same]]
    return best, second


@dataclass(frozen=True)
class SceneMatches:
    """Features matched across a group's views.

    Attributes
    ----------
    q_px : V of (N, 2) px, each point's feature per view (NaN where not matched).
    first_index : (N,) the point's feature index in the first view.
    points_base_mm : (N, 3) triangulated from every view that saw it.
    reprojection_rms_px : (N,)
    n_views : (N,)
    refused_third_view : how many two-view matches a further view refused.
    two_view_only : how many first-view features were matched in one other view only.
    """

    q_px: tuple[Array, ...]
    first_index: NDArray[np.intp]
    points_base_mm: Array
    reprojection_rms_px: Array
    n_views: NDArray[np.int64]
    refused_third_view: int
    two_view_only: int


def match_scene(features: Sequence[Features], T_base_cam: Sequence[Array], camera: CameraModel,
                depth_range_mm: tuple[float, float], tolerance_px: float,
                ratio: float = RATIO) -> SceneMatches:
    """Match the first view's features in every other view along the calibrated epipolar
    lines, check each match in a third view, and triangulate (module docstring).

    Parameters
    ----------
    features : per view, its :class:`Features` (the first view's are the points' anchors).
    T_base_cam : per view, the camera's pose, ``T_base_end X``.
    camera : the intrinsics.
    depth_range_mm : (near, far) along the first view's rays, mm.
    tolerance_px : how far from its epipolar line (and from the reprojection in a third
        view) a feature may be: the features' noise and the calibration's, a few pixels.
    """
    if len(features) < 3:
        raise InputError(f"scene points need at least 3 views (a third checks each match), "
                         f"got {len(features)}")
    if not 0 < depth_range_mm[0] < depth_range_mm[1]:
        raise InputError(f"depth range {depth_range_mm}: must be 0 < near < far")
    first = features[0]
    T_cam0_base = invert(T_base_cam[0])
    matched = [epipolar_matches(first, features[j], invert(T_base_cam[j]) @ T_base_cam[0],
                                camera, depth_range_mm, tolerance_px, ratio)
               for j in range(1, len(features))]
    M = np.stack(matched, axis=1)  # (N0, V-1)
    # A first feature matched in view j but not in view k is looked for in k through its
    # feature in j (the same epipolar matching between j and k); the third view's check
    # below holds it to the first view's too.
    V = len(features)
    for j in range(1, V):
        for k in range(j + 1, V):
            missing = (M[:, j - 1] >= 0) != (M[:, k - 1] >= 0)
            if not missing.any():
                continue
            jk = epipolar_matches(features[j], features[k],
                                  invert(T_base_cam[k]) @ T_base_cam[j], camera,
                                  depth_range_mm, tolerance_px, ratio)
            kj = np.full(len(features[k]), -1, np.intp)
            kj[jk[jk >= 0]] = np.flatnonzero(jk >= 0)
            from_j = missing & (M[:, j - 1] >= 0)
            M[from_j, k - 1] = jk[M[from_j, j - 1]]
            from_k = missing & (M[:, k - 1] >= 0)
            M[from_k, j - 1] = kj[M[from_k, k - 1]]
    count = np.sum(M >= 0, axis=1)
    two_view_only = int(np.sum(count == 1))
    rows = np.flatnonzero(count >= 2)
    q = [np.full((len(rows), 2), np.nan) for _ in range(V)]
    q[0][:] = first.xy[rows]
    for j in range(1, V):
        idx = M[rows, j - 1]
        seen = idx >= 0
        q[j][seen] = features[j].xy[idx[seen]]
    # The third-view check: triangulated from the first view and the first other view that
    # matched it, each further view's feature must be where that point projects.
    refused = 0
    keep = np.ones(len(rows), bool)
    if len(rows):
        first_other = np.argmax(M[rows] >= 0, axis=1) + 1
        pair_q = [np.full((len(rows), 2), np.nan) for _ in range(V)]
        pair_q[0][:] = q[0]
        for j in range(1, V):
            sel = first_other == j
            pair_q[j][sel] = q[j][sel]
        pair = midpoints(pair_q, T_base_cam, camera)
        # In range in front of every view (a point behind one is no point).
        for T in T_base_cam:
            T_cam = invert(T)
            z = (pair @ T_cam[:3, :3].T + T_cam[:3, 3])[:, 2]
            keep &= z > 0
        z = (pair @ T_cam0_base[:3, :3].T + T_cam0_base[:3, 3])[:, 2]
        keep &= (z >= depth_range_mm[0]) & (z <= depth_range_mm[1])
        refused += int(np.sum(~keep))  # behind a view or out of range: the views disagree
        for j in range(1, V):
            check = keep & (first_other != j) & np.isfinite(q[j][:, 0])
            if not check.any():
                continue
            predicted = project(pair[check], T_base_cam[j], camera)
            off = np.linalg.norm(predicted - q[j][check], axis=1)
            bad = np.flatnonzero(check)[~(off <= tolerance_px)]
            keep[bad] = False
            refused += len(bad)
    rows = rows[keep]
    q = [v[keep] for v in q]
    if len(rows) == 0:
        return SceneMatches(tuple(q), rows, np.empty((0, 3)), np.empty(0),
                            np.empty(0, np.int64), refused, two_view_only)
    try:
        tri = triangulate(q, T_base_cam, camera, min_ray_angle_deg=0.0)
        points, rms, n_views = tri.points_base_mm, tri.reprojection_rms_px, tri.n_views
    except GeometryError:
        # A refinement that runs a point behind a view: the rays' midpoints, and their
        # residuals, which the caller's gate then judges.
        points = midpoints(q, T_base_cam, camera)
        sq = np.zeros(len(points))
        n_views = np.zeros(len(points), np.int64)
        for qj, T in zip(q, T_base_cam):
            seen = np.isfinite(qj[:, 0])
            sq[seen] += np.sum((project(points[seen], T, camera) - qj[seen]) ** 2, 1)
            n_views += seen
        rms = np.sqrt(sq / n_views)
    return SceneMatches(tuple(q), rows, points, rms, n_views, refused, two_view_only)


def feature_sigma_px(matches: SceneMatches) -> float:
    """The features' noise, px per coordinate, from the triangulation's residuals: a point
    seen in V views fits 3 unknowns to 2V coordinates, so ``sum rms^2 V / sum (2V - 3)``
    estimates sigma^2."""
    v = matches.n_views.astype(float)
    dof = float(np.sum(2 * v - 3))
    if dof <= 0:
        return float("nan")
    return float(np.sqrt(np.sum(matches.reprojection_rms_px**2 * v) / dof))


def midpoints(q_px: Sequence[Array], T_base_cam: Sequence[Array], camera: CameraModel) -> Array:
    """(N, 3) the point nearest, in the least-squares sense, to the rays of each row's seen
    pixels (NaN rows: not seen): the start :func:`triangulate` refines, computed here
    without its checks so that a wrong match gives a wrong point, not an error."""
    n = len(q_px[0])
    A = np.zeros((n, 3, 3))
    b = np.zeros((n, 3))
    for q, T in zip(q_px, T_base_cam):
        seen = np.isfinite(q[:, 0])
        if not seen.any():
            continue
        rays = np.concatenate([undistort_exact(q[seen], camera), np.ones((seen.sum(), 1))], 1)
        d = rays @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=1)[:, None]
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        A[seen] += P
        b[seen] += P @ T[:3, 3]
    with np.errstate(invalid="ignore"):
        out = np.full((n, 3), np.nan)
        ok = np.linalg.det(A) > 1e-12
        out[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return out


# The patch a marked pixel is found by: (2 r + 1)^2 pixels of its first view.
PATCH_RADIUS_PX = 10
# Candidates along the epipolar segment: spaced so that the patch moves at most this, px.
SEARCH_STEP_PX = 0.25
FINE_STEP_PX = 0.02
# The best correlation below this, and the patch is no match (texture too weak).
MIN_CORRELATION = 0.8
# A second peak this far along the line (px) within this of the best's correlation: ambiguous.
UNIQUE_APART_PX = 3.0
UNIQUE_MARGIN = 0.1


@dataclass(frozen=True)
class PixelMatch:
    """A marked pixel of the first view found in another view.

    ``q_px`` (2,) where it is there, NaN when not found; ``depth_mm`` the depth along the
    first view's ray that puts it there; ``correlation`` the patches' normalised correlation
    at the best depth; ``failure`` why not found ("" when it was)."""

    q_px: Array
    depth_mm: float
    correlation: float
    failure: str = ""


def _sample(image: NDArray[np.float32], xy: Array) -> Array:
    """``image`` at the pixel positions ``xy`` (..., 2), bilinear (NaN outside)."""
    h, w = image.shape
    flat = xy.reshape(-1, 2)
    x, y = flat[:, 0], flat[:, 1]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    x0 = np.clip(np.floor(x).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, h - 2)
    fx, fy = x - x0, y - y0
    v = (image[y0, x0] * (1 - fx) * (1 - fy) + image[y0, x0 + 1] * fx * (1 - fy) +
         image[y0 + 1, x0] * (1 - fx) * fy + image[y0 + 1, x0 + 1] * fx * fy)
    return np.where(inside, v, np.nan).reshape(xy.shape[:-1])


def find_pixel(first: NDArray[np.uint8], other: NDArray[np.uint8], pixel: ArrayLike,
               T_other_first: Array, camera: CameraModel,
               depth_range_mm: tuple[float, float],
               radius_px: int = PATCH_RADIUS_PX) -> PixelMatch:
    """Find the first view's ``pixel`` in ``other`` along its epipolar line: the first
    view's patch around it, taken as a plane facing the first camera at each candidate depth
    (spaced in inverse depth so that the patch moves by SEARCH_STEP_PX at most), projected
    into the other view and correlated with what that view shows there; the best depth,
    refined by a parabola through its neighbours' correlations."""
    from mmv.calibration.camera import project as project_cam

    a = np.asarray(first, np.float32)
    b = np.asarray(other, np.float32)
    p = np.asarray(pixel, float).reshape(2)
    offsets = np.stack(np.meshgrid(np.arange(-radius_px, radius_px + 1),
                                   np.arange(-radius_px, radius_px + 1)), -1).reshape(-1, 2)
    grid = p + offsets
    template = _sample(a, grid)
    if not np.all(np.isfinite(template)):
        return PixelMatch(np.full(2, np.nan), float("nan"), float("nan"),
                          "the pixel's patch leaves the first view")
    template = template - template.mean()
    norm_t = float(np.linalg.norm(template))
    if norm_t < 1e-6:
        return PixelMatch(np.full(2, np.nan), float("nan"), float("nan"),
                          "the pixel's patch is uniform: nothing to find it by")
    rays = np.concatenate([undistort_exact(grid, camera), np.ones((len(grid), 1))], 1)
    R, t = T_other_first[:3, :3], T_other_first[:3, 3]
    centre_ray = np.array([*undistort_exact(p[None], camera)[0], 1.0])
    near, far = depth_range_mm

    def at(inv_depth: Array) -> Array:
        """(K, M, 2) the patch's pixels in the other view at the depths 1 / inv_depth."""
        pts = rays[None] / inv_depth[:, None, None]
        cam = pts @ R.T + t
        out = np.full(cam.shape[:2] + (2,), np.nan)
        ahead = cam[..., 2] > 0
        out[ahead] = project_cam(cam[ahead], camera)
        return out

    # Inverse depths spaced by the step the centre pixel's image takes.
    ends = at(np.array([1 / near, 1 / far]))[:, radius_px * (2 * radius_px + 1) + radius_px]
    length = float(np.linalg.norm(ends[0] - ends[1])) if np.all(np.isfinite(ends)) else 0.0
    n = max(int(np.ceil(length / SEARCH_STEP_PX)) + 1, 3)
    inv = np.linspace(1 / far, 1 / near, n)
    values = _sample(b, at(inv))  # (K, M)
    ok = np.all(np.isfinite(values), axis=1)
    values[~ok] = 0.0
    v = values - values.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        ncc = (v @ template) / (np.linalg.norm(v, axis=1) * norm_t)
    ncc = np.where(ok & np.isfinite(ncc), ncc, -np.inf)  # a uniform place: 0 / 0
    k = int(np.argmax(ncc))
    if not np.isfinite(ncc[k]):
        return PixelMatch(np.full(2, np.nan), float("nan"), float("nan"),
                          "its epipolar segment leaves the other view")
    if ncc[k] < MIN_CORRELATION:
        return PixelMatch(np.full(2, np.nan), float("nan"), float(ncc[k]),
                          f"no patch along its epipolar line correlates (best "
                          f"{ncc[k]:.2f} < {MIN_CORRELATION})")
    # The peak must stand alone: another place along the line, beyond the patch's own
    # correlation length, that correlates nearly as well makes the match a guess.
    apart = int(np.ceil(UNIQUE_APART_PX / SEARCH_STEP_PX))
    others = np.concatenate([ncc[:max(k - apart, 0)], ncc[k + apart + 1:]])
    if others.size and np.max(others) > ncc[k] - UNIQUE_MARGIN:
        return PixelMatch(np.full(2, np.nan), float("nan"), float(ncc[k]),
                          f"ambiguous: two places along its epipolar line correlate alike "
                          f"({ncc[k]:.2f} and {np.max(others):.2f})")
    # Then finely about the best: the correlation's peak at FINE_STEP_PX, refined by a
    # parabola through its neighbours (a coarse grid's parabola locks onto its samples).
    step = inv[1] - inv[0]
    fine = np.linspace(inv[k] - step, inv[k] + step, 2 * int(np.ceil(SEARCH_STEP_PX /
                                                                       FINE_STEP_PX)) + 1)
    fine = fine[fine > 0]
    values = _sample(b, at(fine))
    ok = np.all(np.isfinite(values), axis=1)
    values[~ok] = 0.0
    v = values - values.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        fine_ncc = (v @ template) / (np.linalg.norm(v, axis=1) * norm_t)
    fine_ncc = np.where(ok & np.isfinite(fine_ncc), fine_ncc, -np.inf)
    i = int(np.argmax(fine_ncc))
    best = fine[i]
    if 0 < i < len(fine) - 1 and np.all(np.isfinite(fine_ncc[i - 1:i + 2])):
        denom = fine_ncc[i - 1] - 2 * fine_ncc[i] + fine_ncc[i + 1]
        if denom < 0:
            best = fine[i] + 0.5 * (fine_ncc[i - 1] - fine_ncc[i + 1]) / denom * \
                (fine[1] - fine[0])
    point = centre_ray / best
    q = project_cam((R @ point + t)[None], camera)[0]
    return PixelMatch(q, float(1 / best), float(ncc[k]))
