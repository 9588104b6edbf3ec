"""``mmv measure --scene`` and ``--pixel``: what a measure group's views show, measured by
calibrated motion stereo (docs/method.md, "Measuring a scene").

Per measure group: SIFT features in every view, matched along the epipolar lines the
calibration predicts and checked in a third view (:mod:`mmv.calibration.scene`), triangulated
from every view; each point's covariance from the features' noise (estimated from the
triangulation's residuals), X's covariance and the views' readings (the sources
``mmv measure`` propagates for corners, :func:`mmv.view_noise.view_noise`). Points whose
residuals are beyond the chi-square tail ``REPROJECTION_P`` of the features' noise, or whose
depth sigma is beyond ``max_depth_sigma`` of their depth, are dropped and counted.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.chi2 import chi2_isf
from mmv.calibration.geometry import invert
from mmv.calibration.scene import (
    Features,
    SceneMatches,
    detect_features,
    feature_sigma_px,
    match_scene,
)
from mmv.calibration.triangulation import point_errors
from mmv.errors import InputError
from mmv.formats.calibration_file import Calibration, CalibrationFit
from mmv.formats.dataset import Dataset, Station, read_image
from mmv.pipeline import Observation
from mmv.view_noise import view_noise

Array = NDArray[np.float64]

# Depths a scene point may have, mm: nearer than a hand's length is the camera's own mount,
# farther than this is beyond what a bionic eye's baseline measures.
DEFAULT_DEPTH_RANGE_MM = (150.0, 20_000.0)
# How far from its epipolar line (and its reprojection in a third view) a feature may be, px.
DEFAULT_TOLERANCE_PX = 2.0
# A point whose residuals are this unlikely under the features' noise is a mismatch; the
# noise is estimated again without such points, at most this many times.
REPROJECTION_P = 1e-3
REPROJECTION_PASSES = 4
# A point whose depth sigma is beyond this share of its depth is dropped (default).
DEFAULT_MAX_DEPTH_SIGMA = 0.15


@dataclass(frozen=True)
class SceneOptions:
    """How ``--scene`` measures: the depth range searched, the epipolar tolerance, and the
    bound on a point's depth sigma (a share of its depth)."""

    depth_range_mm: tuple[float, float] = DEFAULT_DEPTH_RANGE_MM
    tolerance_px: float = DEFAULT_TOLERANCE_PX
    max_depth_sigma: float = DEFAULT_MAX_DEPTH_SIGMA

    def __post_init__(self) -> None:
        near, far = self.depth_range_mm
        if not 0 < near < far:
            raise InputError(f"depth range {near:g}..{far:g} mm: must be 0 < near < far")
        if not self.tolerance_px > 0:
            raise InputError(f"epipolar tolerance {self.tolerance_px:g} px: must be > 0")
        if not self.max_depth_sigma > 0:
            raise InputError(f"max depth sigma {self.max_depth_sigma:g}: must be > 0")


@dataclass(frozen=True)
class ScenePoints:
    """One measure group's scene points, in the base frame.

    Attributes
    ----------
    index : the group's place in the dataset's ``measure`` list.
    xyz_mm : (N, 3) the points.
    covariance_mm2 : (N, 3, 3) each point's covariance, every source.
    pixel : (N, 2) where each was seen in the group's first view, px.
    views : (N,) in how many views.
    depth_mm, depth_sigma_mm : (N,) along the first view's optical axis, and its 1 sigma.
    colour : (N, 3) RGB 0..255 from the first view where it has colour, else None.
    q_px : per view (N, 2), each point's feature (NaN where not matched).
    T_base_cam : per view, the camera pose the points were triangulated with.
    features : per view, how many features were found.
    matched, refused_third_view, two_view_only : matches of the first view's features.
    dropped_reprojection, dropped_sigma : points dropped, and why.
    feature_sigma_px : the features' noise the residuals estimate.
    seconds : the group's time.
    failure : why the group gave no points ("" when it did).
    """

    index: int
    xyz_mm: Array
    covariance_mm2: Array
    pixel: Array
    views: NDArray[np.int64]
    depth_mm: Array
    depth_sigma_mm: Array
    colour: NDArray[np.uint8] | None
    q_px: tuple[Array, ...]
    T_base_cam: tuple[Array, ...]
    features: tuple[int, ...]
    matched: int
    refused_third_view: int
    two_view_only: int
    dropped_reprojection: int
    dropped_sigma: int
    feature_sigma_px: float
    seconds: float
    failure: str = ""
    shape: CloudShape | None = None  # the planes Open3D finds in it (cloud_shape)
    shape_note: str = ""  # why there is no shape, where there is none

    @property
    def sigma_mm(self) -> Array:
        """(N, 3) 1 sigma along the base axes."""
        return np.sqrt(np.clip(np.diagonal(self.covariance_mm2, axis1=1, axis2=2), 0, None))


def _colour(path, pixels: Array) -> NDArray[np.uint8] | None:
    """RGB of a colour image at ``pixels`` (nearest), None for a grey image."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 3 or image.dtype != np.uint8:
        return None
    h, w = image.shape[:2]
    u = np.clip(np.round(pixels[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(pixels[:, 1]).astype(int), 0, h - 1)
    return image[v, u, :3][:, ::-1].copy()


def _empty(index: int, features: tuple[int, ...], failure: str, seconds: float,
           matches: SceneMatches | None = None) -> ScenePoints:
    z = np.empty((0, 3))
    return ScenePoints(index, z, np.empty((0, 3, 3)), np.empty((0, 2)), np.empty(0, np.int64),
                       np.empty(0), np.empty(0), None, (), (), features,
                       0 if matches is None else len(matches.first_index),
                       0 if matches is None else matches.refused_third_view,
                       0 if matches is None else matches.two_view_only, 0, 0, float("nan"),
                       seconds, failure)


def detect_views(stations: Sequence[Station], dataset: Dataset, calibration: Calibration,
                 workers: int = 2) -> list[Features]:
    """Each station's image read and its features detected (threads: SIFT releases the
    GIL)."""
    from concurrent.futures import ThreadPoolExecutor

    camera = calibration.camera
    assert camera is not None

    def one(s: Station) -> Features:
        assert s.image is not None  # the caller keeps the stations with images
        image = read_image(s.image, s.where, camera.image_size)
        return detect_features(image, camera)

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        return list(pool.map(one, stations))


def measure_group(index: int, stations: Sequence[Station], dataset: Dataset,
                  calibration: Calibration, fit: CalibrationFit | None,
                  options: SceneOptions, workers: int = 2) -> ScenePoints:
    """The scene points of one measure group (module docstring)."""
    t0 = time.perf_counter()
    camera = calibration.camera
    assert camera is not None
    stations = [s for s in stations if s.image is not None]
    if len(stations) < 3:
        return _empty(index, (), f"{len(stations)} views with images; scene points need 3 (a "
                                 "third checks each match)", time.perf_counter() - t0)
    features = detect_views(stations, dataset, calibration, workers)
    counts = tuple(len(f) for f in features)
    T_base_end = [s.T_base_end for s in stations]
    T_base_cam = [T @ calibration.X for T in T_base_end]
    matches = match_scene(features, T_base_cam, camera, options.depth_range_mm,
                          options.tolerance_px)
    if len(matches.first_index) == 0:
        return _empty(index, counts, "no feature was matched in three views",
                      time.perf_counter() - t0, matches)
    # The features' noise from the residuals. A point's residual sum of squares over it is
    # chi-square on 2V - 3; the points in its tail beyond REPROJECTION_P are mismatches (one
    # view's feature off along its epipolar line passes the third view's check, not this),
    # and the noise is estimated again without them, until no more go.
    good = np.ones(len(matches.first_index), bool)
    sigma = feature_sigma_px(matches)
    for _ in range(REPROJECTION_PASSES):
        v = matches.n_views
        statistic = matches.reprojection_rms_px**2 * v / sigma**2
        dof = 2 * v - 3
        bound = np.array([chi2_isf(float(d), REPROJECTION_P) for d in np.unique(dof)])
        now = good & (statistic <= bound[np.searchsorted(np.unique(dof), dof)])
        sigma = feature_sigma_px(_subset(matches, now)) if now.any() else sigma
        if np.array_equal(now, good):
            break
        good = now
    sigma_kept = sigma
    dropped_reprojection = int(np.sum(~good))
    kept = _subset(matches, good)
    observations = [Observation(s, T, None, None, None) for s, T in zip(stations, T_base_end)]
    noise = view_noise(observations, calibration, dataset, fit)
    # The features' noise as the residuals give it. Those hold the shared sources' (X's, the
    # readings') share too, which the covariance adds again: the sigma errs on the safe side
    # by that share, as subtracting it would err the other way, by the chance of one group's
    # few readings (tests/mmv/test_scene.py; docs/method.md, "Measuring a scene").
    errors = point_errors(list(kept.q_px), T_base_end, calibration.X, camera,
                          corner_sigma_px=sigma_kept, min_ray_angle_deg=0.0,
                          points_base_mm=kept.points_base_mm,
                          **noise.point_error_sources(calibration.covariance))
    cov = errors.covariances
    # Depth along the first view's optical axis, and its sigma.
    T0 = invert(T_base_cam[0])
    axis = T_base_cam[0][:3, 2]
    depth = (kept.points_base_mm @ T0[:3, :3].T + T0[:3, 3])[:, 2]
    depth_sigma = np.sqrt(np.clip(np.einsum("i,nij,j->n", axis, cov, axis), 0, None))
    ok = depth_sigma <= options.max_depth_sigma * depth
    pixel = kept.q_px[0][ok]
    colour = _colour(stations[0].image, pixel)
    return ScenePoints(index, kept.points_base_mm[ok], cov[ok], pixel, kept.n_views[ok],
                       depth[ok], depth_sigma[ok], colour, tuple(q[ok] for q in kept.q_px),
                       tuple(T_base_cam), counts, len(matches.first_index),
                       matches.refused_third_view, matches.two_view_only,
                       dropped_reprojection, int(np.sum(~ok)), sigma_kept,
                       time.perf_counter() - t0,
                       "" if ok.any() else "every point's depth sigma is beyond the bound")


def _subset(m: SceneMatches, keep: NDArray[np.bool_]) -> SceneMatches:
    return SceneMatches(tuple(q[keep] for q in m.q_px), m.first_index[keep],
                        m.points_base_mm[keep], m.reprojection_rms_px[keep], m.n_views[keep],
                        m.refused_third_view, m.two_view_only)


def measure_scene(dataset: Dataset, calibration: Calibration, fit: CalibrationFit | None,
                  options: SceneOptions | None = None, workers: int = 2
                  ) -> tuple[ScenePoints, ...]:
    """The scene points of every measure group of ``dataset`` (poses through the
    calibration's head where it has one: ``dataset`` as :func:`mmv.measure.measure_dataset`
    prepared it)."""
    if dataset.setup == "eye_to_hand":
        raise InputError("--scene: a camera fixed in the base sees the scene from one place: "
                         "there is no motion to measure it by (eye_to_hand)")
    from mmv.errors import MissingFeature
    from mmv.optional import load_open3d

    options = SceneOptions() if options is None else options
    groups = [measure_group(i, g, dataset, calibration, fit, options, workers)
              for i, g in enumerate(dataset.measure)]
    try:
        o3d = load_open3d("the scene's planes")
    except MissingFeature as e:
        return tuple(replace(sp, shape_note=str(e)) for sp in groups)
    return tuple(replace(sp, shape=cloud_shape(sp, o3d),
                         shape_note="" if len(sp.xyz_mm) >= 30 else "fewer than 30 points")
                 for sp in groups)


@dataclass(frozen=True)
class MarkedPoint:
    """A pixel the user marked in a group's first view, measured (``--pixel``).

    ``xyz_mm`` (3,) and ``covariance_mm2`` (3, 3) in the base frame, NaN when not measured;
    ``q_px`` per view where it was found; ``correlation`` per other view; ``failure`` why it
    was not measured ("" when it was)."""

    pixel: tuple[float, float]
    xyz_mm: Array
    covariance_mm2: Array
    q_px: tuple[Array, ...]
    correlation: tuple[float, ...]
    failure: str = ""

    @property
    def sigma_mm(self) -> Array:
        """(3,) 1 sigma along the base axes."""
        return np.sqrt(np.clip(np.diag(self.covariance_mm2), 0, None))


@dataclass(frozen=True)
class Ruler:
    """The marked pixels of one measure group, and the distances between them with their
    1 sigma (the points' shared sources, X and the readings, correlate them: a distance's
    sigma is not the points' sigmas added)."""

    index: int
    points: tuple[MarkedPoint, ...]
    distances: tuple[tuple[int, int, float, float], ...]  # (i, j, mm, sigma mm)
    sigma_px: float  # the matching noise the points' covariance assumes


def measure_pixels(index: int, stations: Sequence[Station], dataset: Dataset,
                   calibration: Calibration, fit: CalibrationFit | None,
                   pixels: Sequence[tuple[float, float]], options: SceneOptions,
                   feature_sigma: float | None = None) -> Ruler:
    """Find each marked pixel of the group's first view in its other views along the
    epipolar line (:func:`mmv.calibration.scene.find_pixel`), triangulate it from every view
    that found it (a third view must agree within the epipolar tolerance), and give each
    point and each distance between two of them with 1 sigma.

    The matching noise is measured on the group itself: :data:`CALIBRATION_PIXELS` textured
    pixels on a grid of the first view, found the same way, their residuals pooled
    (:func:`_matching_sigma`); the marked points' own residuals are pooled in too."""
    from mmv.calibration.scene import find_pixel
    from mmv.calibration.triangulation import triangulate

    camera = calibration.camera
    assert camera is not None
    stations = [s for s in stations if s.image is not None]
    if len(stations) < 3:
        raise InputError(f"--pixel: measure group {index} has {len(stations)} views with "
                         "images; a marked pixel needs 3 (a third checks each match)")
    images = [read_image(s.image, s.where, camera.image_size) for s in stations
              if s.image is not None]
    T_base_end = [s.T_base_end for s in stations]
    T_base_cam = [T @ calibration.X for T in T_base_end]
    grid = _grid_pixels(images[0], camera.image_size)

    def find_all(marked):
        out = []
        for pixel in marked:
            q = [np.array(pixel, float)]
            scores, failure = [], ""
            for j in range(1, len(images)):
                m = find_pixel(images[0], images[j], pixel,
                               invert(T_base_cam[j]) @ T_base_cam[0], camera,
                               options.depth_range_mm)
                q.append(m.q_px)
                scores.append(m.correlation)
                if m.failure and not failure:
                    failure = m.failure if "first view" in m.failure else \
                        f"view {j}: {m.failure}"
            # A view that did not find it is left out; the pixel is refused only when fewer
            # than three views (its own among them) are left.
            found_in = sum(np.all(np.isfinite(v)) for v in q)
            out.append((pixel, q, tuple(scores),
                        failure if found_in < 3 or "first view" in failure else ""))
        return out

    on_grid = find_all(grid)
    reference = _matching_sigma(on_grid, images, T_base_cam, camera, options)
    # How well a right match correlates here: the grid's matches, median and spread. A
    # marked pixel's match well below them is of a point hidden in that view (the next best
    # place along the line is then a wrong one), whatever its own peak looks like.
    scores = np.array([c for _, _, cs, failure in on_grid if not failure for c in cs
                       if np.isfinite(c)])
    low_score = 0.0
    if scores.size >= 10:
        median = float(np.median(scores))
        low_score = median - CORRELATION_MADS * float(np.median(np.abs(scores - median)))
    if np.isfinite(reference):
        feature_sigma = reference
    elif feature_sigma is None:
        feature_sigma = float("nan")
    found = find_all(pixels)
    for k, (pixel, q, cs, failure) in enumerate(found):
        worst = min((c for c in cs if np.isfinite(c)), default=np.nan)
        if not failure and worst < low_score:
            found[k] = (pixel, q, cs, f"its match correlates less ({worst:.2f}) than the group's "
                                      f"do (below {low_score:.2f}): hidden in a view, or a wrong "
                                      "match")
    # Each match found back in the first view by its own patch: a match that does not find
    # its way back to the marked pixel (within the round trip's chi-square tail) is a wrong
    # peak along the line, however well the views agree on it.
    if np.isfinite(feature_sigma):
        bound = 2 * feature_sigma**2 * chi2_isf(1.0, REPROJECTION_P)
        for k, (pixel, q, scores, failure) in enumerate(found):
            if failure:
                continue
            for j in range(1, len(images)):
                if not np.all(np.isfinite(q[j])):
                    continue
                back = find_pixel(images[j], images[0], q[j],
                                  invert(T_base_cam[0]) @ T_base_cam[j], camera,
                                  options.depth_range_mm)
                miss = float(np.linalg.norm(back.q_px - q[0])) if not back.failure else np.inf
                if not miss**2 <= bound:
                    found[k] = (pixel, q, scores,
                                f"view {j}: its match does not find its way back (the search "
                                f"from there misses the pixel by {miss:.2f} px): a wrong "
                                "peak along the epipolar line")
                    break
    # The pixels found in three views or more, and not refused on the way.
    rows = [k for k, (_, q, _, failure) in enumerate(found)
            if not failure and sum(np.all(np.isfinite(v)) for v in q) >= 3]
    points: list[MarkedPoint | None] = [None] * len(found)
    sigma = feature_sigma if np.isfinite(feature_sigma) else DEFAULT_TOLERANCE_PX / 3
    if rows:
        q_px = [np.array([found[k][1][j] for k in rows]) for j in range(len(images))]
        tri = triangulate(q_px, T_base_cam, camera, min_ray_angle_deg=0.0)
        v = tri.n_views.astype(float)
        # A marked point whose views disagree beyond the features' noise (the chi-square
        # tail REPROJECTION_P on 2V - 3) is refused: a patch across an edge, a repeated
        # texture. The others' residuals may say the matching is noisier than the features.
        tested = sigma  # the noise the agreement is judged by, as the refusal says
        statistic = tri.reprojection_rms_px**2 * v / tested**2
        agree = np.array([st <= chi2_isf(2 * n - 3, REPROJECTION_P)
                          for st, n in zip(statistic, v)])
        if agree.any():
            own = float(np.sqrt(np.sum((tri.reprojection_rms_px**2 * v)[agree]) /
                                np.sum((2 * v - 3)[agree])))
            sigma = max(sigma, own)
        observations = [Observation(s, T, None, None, None)
                        for s, T in zip(stations, T_base_end)]
        noise = view_noise(observations, calibration, dataset, fit)
        errors = point_errors(q_px, T_base_end, calibration.X, camera, corner_sigma_px=sigma,
                              min_ray_angle_deg=0.0, points_base_mm=tri.points_base_mm,
                              **noise.point_error_sources(calibration.covariance))
        cov = errors.covariances
        for r, k in enumerate(rows):
            pixel, q, scores, _ = found[k]
            if agree[r]:
                points[k] = MarkedPoint(tuple(pixel), tri.points_base_mm[r], cov[r],
                                        tuple(q), scores)
                continue
            points[k] = MarkedPoint(
                tuple(pixel), np.full(3, np.nan), np.full((3, 3), np.nan), tuple(q), scores,
                f"its views disagree: residual RMS {tri.reprojection_rms_px[r]:.2f} px, beyond "
                f"the matching noise {tested:.2f} px (a patch across an edge, or a repeated "
                "texture)")
        distances = []
        good = [r for r, k in enumerate(rows)
                if (point := points[k]) is not None and not point.failure]
        for a_i, a in enumerate(good):
            for b in good[a_i + 1:]:
                d = tri.points_base_mm[a] - tri.points_base_mm[b]
                length = float(np.linalg.norm(d))
                w = np.zeros((1, len(rows), 3))
                if length > 0:
                    w[0, a], w[0, b] = d / length, -d / length
                    var = float(errors.covariance_of(w)[0, 0])
                else:
                    # One point marked twice: the distance is 0, its sigma the spread of the
                    # difference along any axis (the largest).
                    pair = np.zeros((3, len(rows), 3))
                    pair[:, a], pair[:, b] = np.eye(3), -np.eye(3)
                    var = float(np.max(np.linalg.eigvalsh(errors.covariance_of(pair))))
                distances.append((rows[a], rows[b], length, float(np.sqrt(max(var, 0.0)))))
    else:
        distances = []
    nan3 = np.full(3, np.nan)
    out = tuple(p if p is not None else
                MarkedPoint(tuple(found[k][0]), nan3, np.full((3, 3), np.nan),
                            tuple(found[k][1]), found[k][2],
                            found[k][3] or "found in fewer than 3 views")
                for k, p in enumerate(points))
    return Ruler(index, out, tuple(distances), float(sigma))


# Pixels of the first view on which a group's matching noise is measured for --pixel.
CALIBRATION_PIXELS = 48
# A marked pixel's match correlating this many median absolute deviations below the grid's
# median is refused.
CORRELATION_MADS = 6.0


def _grid_pixels(image: NDArray[np.uint8], size: tuple[int, int]) -> list[tuple[float, float]]:
    """Up to CALIBRATION_PIXELS pixels on a grid over the middle of the image, the most
    textured first (their patches' grey-level spread)."""
    w, h = size
    us = np.linspace(0.2 * w, 0.8 * w, 8)
    vs = np.linspace(0.2 * h, 0.8 * h, 8)
    candidates = [(float(round(u)), float(round(v))) for v in vs for u in us]
    spread = [float(np.std(image[int(v) - 10:int(v) + 11, int(u) - 10:int(u) + 11]))
              for u, v in candidates]
    order = np.argsort(spread)[::-1]
    return [candidates[k] for k in order[:CALIBRATION_PIXELS] if spread[k] > 2.0]


def _matching_sigma(found, images, T_base_cam: Sequence[Array], camera,
                    options: SceneOptions) -> float:
    """The matching noise, px per coordinate, of pixels found in every view.

    A pixel is found by the first view's patch, whose own noise moves every view's match
    alike: the triangulation's residuals cannot see that part. Each match is therefore
    found back in the first view by its own patch (the same search, the other way): the
    round trip's miss has twice the variance of one search's error, whatever its cause. The
    larger of that and the residuals' estimate is the noise; the pixels in the chi-square
    tail (REPROJECTION_P) of a first, robust (median) estimate are left out of both. NaN
    with fewer than 5 pixels found in every view."""
    from mmv.calibration.scene import find_pixel
    from mmv.calibration.triangulation import triangulate

    complete = [q for _, q, _, failure in found
                if not failure and all(np.all(np.isfinite(v)) for v in q)]
    if len(complete) < 5:
        return float("nan")
    q_px = [np.array([q[j] for q in complete]) for j in range(len(T_base_cam))]
    tri = triangulate(q_px, T_base_cam, camera, min_ray_angle_deg=0.0)
    v = tri.n_views.astype(float)
    sq = tri.reprojection_rms_px**2 * v
    dof = 2 * v - 3
    misses = []
    for q in complete:
        for j in range(1, len(images)):
            back = find_pixel(images[j], images[0], q[j],
                              invert(T_base_cam[0]) @ T_base_cam[j], camera,
                              options.depth_range_mm)
            misses.append(float(np.sum((back.q_px - q[0]) ** 2)) if not back.failure
                          else np.nan)
    miss = np.array(misses).reshape(len(complete), len(images) - 1)
    # Per pixel: its residuals and its round trips, each as a chi-square-like sum.
    trip_sq = np.nansum(miss, axis=1) / 2  # a round trip's miss: two searches' errors
    trip_dof = np.sum(np.isfinite(miss), axis=1).astype(float)
    robust = max(float(np.sqrt(np.median(sq / dof))),
                 float(np.sqrt(np.nanmedian(trip_sq / np.maximum(trip_dof, 1))) / 0.83),
                 1e-6)
    keep = (sq / robust**2 <= chi2_isf(float(dof[0]), REPROJECTION_P)) & \
        (trip_sq / robust**2 <= chi2_isf(float(max(trip_dof.max(), 1)), REPROJECTION_P))
    if not keep.any():
        return robust
    residual = float(np.sqrt(np.sum(sq[keep]) / np.sum(dof[keep])))
    trips = float(np.sqrt(np.sum(trip_sq[keep]) / max(np.sum(trip_dof[keep]), 1)))
    return max(residual, trips)


# Planes looked for in a group's cloud at most, and the share of its points one must hold.
MAX_PLANES = 5
MIN_PLANE_SHARE = 0.1
# A point is on a plane within this many of the cloud's median depth sigma.
PLANE_SIGMAS = 2.5


@dataclass(frozen=True)
class ScenePlane:
    """A plane found in a group's scene points: its unit ``normal`` and a ``point_mm`` on it
    (the total-least-squares plane of its inliers, base frame), how many points lie on it,
    and the paper's out-of-plane metrics over them (D_max, D_mean: distances to that
    plane, mm)."""

    normal: Array
    point_mm: Array
    inliers: int
    D_max_mm: float
    D_mean_mm: float


@dataclass(frozen=True)
class CloudShape:
    """What Open3D finds in a group's cloud: the planes (largest first), how many points a
    statistical outlier filter sets apart (20 neighbours, 3 sigma), and each point's normal
    (for the PLY)."""

    planes: tuple[ScenePlane, ...]
    statistical_outliers: int
    normals: Array


def cloud_shape(sp: ScenePoints, o3d) -> CloudShape | None:
    """The planes of a group's scene points (Open3D's RANSAC, one plane after another on
    what the last left, within PLANE_SIGMAS of the cloud's median depth sigma, as long as a
    plane holds MIN_PLANE_SHARE of the points), its statistical outliers and its normals;
    None for fewer than 30 points."""
    n = len(sp.xyz_mm)
    if n < 30:
        return None
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sp.xyz_mm))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=20))
    normals = np.asarray(cloud.normals).copy()
    _, kept = cloud.remove_statistical_outlier(nb_neighbors=20, std_ratio=3.0)
    threshold = PLANE_SIGMAS * float(np.median(sp.depth_sigma_mm))
    left = np.arange(n)
    planes = []
    for _ in range(MAX_PLANES):
        if len(left) < MIN_PLANE_SHARE * n or len(left) < 3:
            break
        part = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sp.xyz_mm[left]))
        _, inliers = part.segment_plane(distance_threshold=threshold, ransac_n=3,
                                        num_iterations=1000, probability=0.9999)
        inliers = np.asarray(inliers, int)
        if len(inliers) < MIN_PLANE_SHARE * n:
            break
        points = sp.xyz_mm[left[inliers]]
        centre = points.mean(axis=0)
        normal = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
        d = np.abs((points - centre) @ normal)
        planes.append(ScenePlane(normal, centre, len(inliers), float(d.max()),
                                 float(d.mean())))
        left = np.delete(left, inliers)
    return CloudShape(tuple(planes), n - len(kept), normals)
