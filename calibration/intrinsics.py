"""Camera intrinsics and distortion from checkerboard views (``cv2.calibrateCameraExtended``),
with a distortion model no richer than the views determine.

A richer model always lowers the fit's own RMS; what it adds is only worth keeping when the
views pin it down. Few views of a board that covers little of the image let k2, k3 and the
tangential terms trade against the focal length and the principal point: their fit looks
better while K moves away from the lens's, and PnP, hence the hand-eye, follows K.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel
from mmv.errors import GeometryError, InputError

Array = NDArray[np.float64]

# OpenCV's distortion coefficients, in its vector's order.
COEFFICIENTS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
# The coefficients are added in these groups, each only beside the one it needs (k3 beside
# k2; the rational denominator k4 k5 k6 beside k3); k1 is always estimated.
TERM_GROUPS: dict[str, str | None] = {"k2": None, "p1 p2": None, "k3": "k2",
                                      "k4 k5 k6": "k3"}
# A freed coefficient counts as determined when it is this many of its sigmas from 0.
DETERMINED_SIGMAS = 3.0
# A richer model is kept when the held-out views' reprojection RMS falls by this share, and
# by this much (px: below it, the rounding of float32 corners, which OpenCV takes) ...
MIN_HELD_OUT_GAIN = 0.01
MIN_HELD_OUT_GAIN_PX = 0.001
# ... and the fall is real at this confidence, one-sided, paired over the held-out views.
GAIN_CONFIDENCE = 0.95
# Held-out views: each view is left out once, in at most this many folds (each a calibration).
MAX_FOLDS = 10
# The warnings' bounds: OpenCV's tutorial asks for 10 views or more; 1 sigma of fx, fy above
# 1 % moves every board distance, so X's translation along the view, by as much; a principal
# point uncertain by 1 % of the image side tilts every board pose; distortion outside the
# boards' outlines is extrapolated.
MIN_VIEWS = 10
MAX_FOCAL_SIGMA = 0.01
MAX_CENTRE_SIGMA = 0.01
MIN_COVERAGE = 0.5


@dataclass(frozen=True)
class IntrinsicsResult:
    """A calibrated camera, its fit and how well the views determine it.

    Attributes
    ----------
    camera : the camera; ``dist`` holds 5 coefficients, 8 with the rational model.
    rms_px : RMS reprojection error of the fit, px.
    per_view_rms_px : per view, px.
    sigma_K_px : 1-sigma of fx, fy, cx, cy, px (OpenCV's, from the fit's residuals: a lower
        bound where the errors are systematic rather than independent noise).
    sigma_dist : 1-sigma of each ``camera.dist`` coefficient; 0 where held at 0.
    free : the distortion coefficients estimated ("k1", "k2", ...); the others are held at 0.
    held_out_rms_px : RMS reprojection error of each view from intrinsics calibrated without
        it (its pose by PnP), px; None where such a calibration failed (the model is then
        k1 alone, or the one asked for).
    coverage : share of the image inside the board's outline in at least one view, 0..1.
    warnings : why the intrinsics are poorly determined, one sentence each; empty when they
        are not.
    """

    camera: CameraModel
    rms_px: float
    per_view_rms_px: tuple[float, ...]
    sigma_K_px: tuple[float, float, float, float]
    sigma_dist: tuple[float, ...]
    free: tuple[str, ...]
    held_out_rms_px: float | None
    coverage: float
    warnings: tuple[str, ...]

    def summary(self) -> str:
        """One line: K and the estimated coefficients with their sigmas, the fixed ones, the
        fit and held-out RMS."""
        K, s = self.camera.K, self.sigma_K_px
        values = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        parts = [", ".join(f"{n} {v:.1f} +- {e:.1f}"
                           for n, v, e in zip(("fx", "fy", "cx", "cy"), values, s)) + " px"]
        parts += [f"{n} {self.camera.dist[i]:.4g} +- {self.sigma_dist[i]:.2g}"
                  for i, n in enumerate(COEFFICIENTS[:len(self.camera.dist)]) if n in self.free]
        held = [n for n in COEFFICIENTS[:len(self.camera.dist)] if n not in self.free]
        line = "intrinsics: " + ", ".join(parts)
        if held:
            line += f"; {' '.join(held)} held at 0"
        line += f"; RMS {self.rms_px:.3f} px"
        if self.held_out_rms_px is not None:
            line += f", held-out {self.held_out_rms_px:.3f} px"
        return line


@dataclass(frozen=True)
class _Fit:
    rms_px: float
    K: Array
    dist: Array
    sigma: Array  # OpenCV's 18 intrinsic sigmas: fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6 s1..ty
    per_view_rms_px: Array


def calibrate_intrinsics(
    views_q_px: list[Array], p_board_mm: Array | list[Array], image_size: tuple[int, int],
    distortion: str | None = None,
) -> IntrinsicsResult:
    """Calibrate K and the distortion from several views of one board.

    The distortion model starts at k1 alone and grows by one of :data:`TERM_GROUPS` at a
    time while the views determine it: every coefficient the group adds at least
    :data:`DETERMINED_SIGMAS` of its sigmas from 0, and the reprojection of held-out views
    (each view's pose by PnP, the intrinsics calibrated without it) better by at least
    :data:`MIN_HELD_OUT_GAIN` and :data:`MIN_HELD_OUT_GAIN_PX`, and by a one-sided t-test
    over the views (on the log of each view's ratio) at :data:`GAIN_CONFIDENCE`. Of the
    groups that pass, the one with the lowest held-out error is added; the search ends when
    none passes.

    Parameters
    ----------
    views_q_px : per view (N_v, 2) corners, pixels.
    p_board_mm : (N, 3) corners in the board frame, mm, the same for every view; or per view
        (N_v, 3) the board points of that view's corners (a partly seen ChArUco board).
    image_size : (width, height), pixels.
    distortion : the coefficients to estimate, e.g. "k1 k2 p1 p2", the others held at 0;
        None chooses.
    """
    free = ("k1",) if distortion is None else _check_distortion(distortion)
    if len(views_q_px) < 3:
        raise GeometryError(
            f"intrinsics need at least 3 views with the board found, got {len(views_q_px)}; "
            "add intrinsics images with the board tilted in different directions"
        )
    per_view = p_board_mm if isinstance(p_board_mm, list) else [p_board_mm] * len(views_q_px)
    obj = [np.ascontiguousarray(p, dtype=np.float32).reshape(-1, 1, 3) for p in per_view]
    img = [np.ascontiguousarray(q, dtype=np.float32).reshape(-1, 1, 2) for q in views_q_px]
    size = (int(image_size[0]), int(image_size[1]))
    fit = _fit(obj, img, size, free)
    if fit is None:
        raise GeometryError(f"OpenCV's calibrateCamera failed on these views with "
                            f"{' '.join(free)}; add views with the board tilted in different "
                            "directions")
    held = _held_out_mse(obj, img, size, free)
    while distortion is None and held is not None:
        best = None
        for group, needs in TERM_GROUPS.items():
            added = tuple(group.split())
            if added[0] in free or (needs is not None and needs not in free):
                continue
            richer = tuple(c for c in COEFFICIENTS if c in free or c in added)
            candidate = _fit(obj, img, size, richer)
            if candidate is None or not _determined(candidate, added):
                continue
            candidate_held = _held_out_mse(obj, img, size, richer)
            if candidate_held is None or not _real_gain(held, candidate_held):
                continue
            if best is None or np.mean(candidate_held) < np.mean(best[2]):
                best = (richer, candidate, candidate_held)
        if best is None:
            break
        free, fit, held = best
    n_dist = 8 if "k6" in free else 5
    camera = CameraModel(size, fit.K, fit.dist.ravel()[:n_dist])
    sigma_dist = tuple(float(fit.sigma[4 + i]) if c in free else 0.0
                       for i, c in enumerate(COEFFICIENTS[:n_dist]))
    sigma_K = tuple(float(v) for v in fit.sigma[:4])
    coverage = _coverage(img, size)
    return IntrinsicsResult(
        camera, fit.rms_px, tuple(float(v) for v in fit.per_view_rms_px),
        (sigma_K[0], sigma_K[1], sigma_K[2], sigma_K[3]), sigma_dist, free,
        None if held is None else float(np.sqrt(np.mean(held))), coverage,
        _warnings(len(img), camera, sigma_K, coverage))


def _check_distortion(distortion: str) -> tuple[str, ...]:
    """The coefficients named, in OpenCV's order, when they are k1 and whole TERM_GROUPS
    each beside the one it needs."""
    names = set(distortion.split())
    groups = [set(g.split()) for g in TERM_GROUPS]
    ok = "k1" in names and names <= set(COEFFICIENTS) and \
        all(g <= names or not g & names for g in groups) and \
        all(needs is None or not set(g.split()) & names or needs in names
            for g, needs in TERM_GROUPS.items())
    if not ok:
        raise InputError(f"distortion {distortion!r}: must be k1 and any of "
                         f"{', '.join(repr(g) for g in TERM_GROUPS)}, k3 only beside k2 and "
                         "k4 k5 k6 only beside k3")
    return tuple(c for c in COEFFICIENTS if c in names)


def _flags(free: tuple[str, ...]) -> int:
    """OpenCV's flags that hold every coefficient not in ``free`` at 0."""
    flags = 0 if "k2" in free else cv2.CALIB_FIX_K2
    flags |= 0 if "k3" in free else cv2.CALIB_FIX_K3
    flags |= 0 if "p1" in free else cv2.CALIB_ZERO_TANGENT_DIST
    return flags | (cv2.CALIB_RATIONAL_MODEL if "k4" in free else 0)


def _fit(obj: list[NDArray], img: list[NDArray], size: tuple[int, int],
         free: tuple[str, ...]) -> _Fit | None:
    """OpenCV's calibration estimating the coefficients ``free``; None where it fails (too few
    views for a model)."""
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-12)
    try:
        rms, K, dist, _, _, sigma, _, per_view = cv2.calibrateCameraExtended(
            obj, img, size, None, None, flags=_flags(free), criteria=criteria)
    except cv2.error:
        return None
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist)) and np.isfinite(rms)):
        return None
    return _Fit(float(rms), K, dist.ravel(), sigma.ravel(), per_view.ravel())


def _determined(fit: _Fit, added: tuple[str, ...]) -> bool:
    """Whether every coefficient ``added`` is DETERMINED_SIGMAS of its sigmas from 0."""
    return all(abs(fit.dist[i]) >= DETERMINED_SIGMAS * fit.sigma[4 + i]
               for i in (COEFFICIENTS.index(c) for c in added))


def _held_out_mse(obj: list[NDArray], img: list[NDArray], size: tuple[int, int],
                  free: tuple[str, ...]) -> Array | None:
    """Per view, the mean squared reprojection error (px^2) of the view with intrinsics
    calibrated on the other folds and its pose by PnP; None where a calibration or PnP
    fails."""
    n = len(img)
    folds = min(n, MAX_FOLDS)
    mse = np.empty(n)
    for fold in range(folds):
        out = [i for i in range(n) if i % folds == fold]
        kept = [i for i in range(n) if i % folds != fold]
        fit = _fit([obj[i] for i in kept], [img[i] for i in kept], size, free)
        if fit is None:
            return None
        for i in out:
            ok, rvec, tvec = cv2.solvePnP(obj[i], img[i], fit.K, fit.dist,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok:
                return None
            q, _ = cv2.projectPoints(obj[i], rvec, tvec, fit.K, fit.dist)
            mse[i] = float(np.mean(np.sum((q - img[i]).reshape(-1, 2) ** 2, axis=1)))
    return mse if np.all(np.isfinite(mse)) and np.all(mse > 0) else None


def _real_gain(simpler: Array, richer: Array) -> bool:
    """Whether the richer model's held-out errors (per view, px^2) are lower in RMS by at
    least MIN_HELD_OUT_GAIN and MIN_HELD_OUT_GAIN_PX, and by a one-sided paired t-test at
    GAIN_CONFIDENCE.

    The test is on the log of each view's ratio: views differ in their errors' scale (a view
    near the image's edge gains most from a distortion term), and a difference of squares
    would let one view decide.
    """
    from scipy.stats import t

    before, after = np.sqrt(np.mean(simpler)), np.sqrt(np.mean(richer))
    if before - after < max(MIN_HELD_OUT_GAIN * before, MIN_HELD_OUT_GAIN_PX):
        return False
    d = np.log(simpler) - np.log(richer)
    sd = float(np.std(d, ddof=1))
    if sd == 0.0:
        return bool(np.mean(d) > 0)
    return bool(np.mean(d) / (sd / np.sqrt(len(d))) > t.ppf(GAIN_CONFIDENCE, len(d) - 1))


def _coverage(img: list[NDArray], size: tuple[int, int]) -> float:
    """Share of the image inside the convex outline of the corners of at least one view,
    on a grid of about 256 cells a side."""
    scale = 256.0 / max(size)
    w, h = max(1, round(size[0] * scale)), max(1, round(size[1] * scale))
    mask = np.zeros((h, w), np.uint8)
    for q in img:
        hull = cv2.convexHull(np.asarray(q, np.float32).reshape(-1, 2) * scale)
        cv2.fillConvexPoly(mask, np.round(hull).astype(np.int32), 1)
    return float(mask.mean())


def _warnings(n_views: int, camera: CameraModel, sigma_K: tuple[float, ...],
              coverage: float) -> tuple[str, ...]:
    out = []
    if n_views < MIN_VIEWS:
        out.append(f"the intrinsics rest on {n_views} views of the board; {MIN_VIEWS} or more, "
                   "tilted in different directions, determine them (OpenCV's advice)")
    K = camera.K
    focal = max(sigma_K[0] / K[0, 0], sigma_K[1] / K[1, 1])
    if focal > MAX_FOCAL_SIGMA:
        out.append(f"the focal length is known to {100 * focal:.1f} % (1 sigma), which scales "
                   "every board distance by as much")
    w, h = camera.image_size
    centre = max(sigma_K[2] / w, sigma_K[3] / h)
    if centre > MAX_CENTRE_SIGMA:
        out.append(f"the principal point is known to {100 * centre:.1f} % of the image side "
                   "(1 sigma), which tilts every board pose")
    if coverage < MIN_COVERAGE:
        out.append(f"the board covers {100 * coverage:.0f} % of the image over all views; "
                   "the distortion elsewhere is extrapolated: show it near the edges and "
                   "corners too")
    return tuple(out)
