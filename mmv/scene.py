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
from dataclasses import dataclass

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
                          corner_sigma_px=sigma_kept, X_covariance=calibration.covariance,
                          joint_angles_rad=noise.angles,
                          joint_sigma_rad=noise.joint_sigma_rad if noise.angles else 0.0,
                          view_covariances=noise.view_covariances, min_ray_angle_deg=0.0,
                          points_base_mm=kept.points_base_mm)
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
    options = SceneOptions() if options is None else options
    return tuple(measure_group(i, g, dataset, calibration, fit, options, workers)
                 for i, g in enumerate(dataset.measure))
