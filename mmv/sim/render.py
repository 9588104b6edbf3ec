"""The simulator's renderer: a flat board plate seen through the camera's distorted lens.

Each pixel is the mean of S x S samples over its area (anti-aliasing). A sample's ray is the
bilinear blend of the exact undistorted rays at the four pixel centres around it
(:class:`RayMap`, computed once per camera); the board-plane homography takes a ray to board
coordinates, where the plate's texture (:class:`PlateTexture`) gives the albedo of the texel
it falls in, unless an occluder lies there.

Most pixels see one texel's colour only, and their S x S samples all come out the same. The
renderer finds them without casting their samples: a sample's ray is a convex blend of pixel
centre rays, and a homography maps convex blends to convex blends (where the plane is in
front), so every sample of a pixel lies in the convex hull of the board points of the 3 x 3
pixel centres around it, and within their bounding box of texels. A pixel whose box holds
one colour, and whose nine points lie all inside or all beyond one edge of each occluder, is
that colour; only the others (an eighth of a chessboard view, a fifth of a ChArUco one) are
sampled. The result is the same image as sampling every pixel, to rounding
(tests/mmv/sim/test_render.py keeps the every-sample renderer as the reference).

Conventions: ``docs/conventions.md`` (pixel centres, ``T_cam_board``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mmv.calibration.camera import CameraModel, undistort_exact

Array = NDArray[np.float64]



@dataclass(frozen=True)
class Occluder:
    """A flat object lying on the board (a hand, a clamp, a cable) that hides part of it.

    A rectangle in the board plane, drawn over the print in a uniform grey.

    Attributes
    ----------
    centre_mm : (x, y) centre in the board frame, mm.
    size_mm : (length, width) of the rectangle, mm.
    angle_deg : angle of its length from the board's x axis, degrees.
    grey : its albedo, 0 (black) .. 1 (white).
    """

    centre_mm: tuple[float, float]
    size_mm: tuple[float, float]
    angle_deg: float
    grey: float

    def frame(self, x_mm: Array, y_mm: Array) -> tuple[Array, Array]:
        """Board points (any shape, mm) in the rectangle's frame: along its length and
        across it from its centre, mm."""
        a = np.radians(self.angle_deg)
        dx, dy = x_mm - self.centre_mm[0], y_mm - self.centre_mm[1]
        return dx * np.cos(a) + dy * np.sin(a), -dx * np.sin(a) + dy * np.cos(a)

    def covers(self, x_mm: Array, y_mm: Array, margin_mm: float = 0.0) -> NDArray[np.bool_]:
        """Whether board points (any shape, mm) lie on the rectangle grown by ``margin_mm``."""
        along, across = self.frame(x_mm, y_mm)
        return (np.abs(along) <= self.size_mm[0] / 2 + margin_mm) & \
            (np.abs(across) <= self.size_mm[1] / 2 + margin_mm)

    def json(self) -> dict:
        """The occluder as truth.json records it."""
        return {"centre_mm": list(self.centre_mm), "size_mm": list(self.size_mm),
                "angle_deg": self.angle_deg, "grey": self.grey}

class RayMap:
    """The exact undistorted rays of a camera's pixels, and of their sub-pixel samples.

    Parameters
    ----------
    camera : CameraModel
    supersample : int
        S: samples per pixel along each axis, at ``(k + 0.5) / S - 0.5`` px from its centre.
    """

    def __init__(self, camera: CameraModel, supersample: int) -> None:
        self.camera = camera
        self.supersample = supersample
        self._rays: Array | None = None
        self.offsets_px = (np.arange(supersample) + 0.5) / supersample - 0.5

    def pixel_rays(self) -> Array:
        """(H+2, W+2, 2) normalised rays at pixel centres -1..W, -1..H (index = pixel + 1)."""
        if self._rays is None:
            w, h = self.camera.image_size
            uu, vv = np.meshgrid(np.arange(-1, w + 1), np.arange(-1, h + 1))
            q = np.stack([uu.ravel(), vv.ravel()], 1).astype(float)
            self._rays = undistort_exact(q, self.camera).reshape(h + 2, w + 2, 2)
        return self._rays

    def sample_rays(self, u: NDArray[np.int64], v: NDArray[np.int64]) -> Array:
        """(N, S, S, 2) rays of the samples of pixels ``(u[i], v[i])``, rows (v) first.

        Bilinear between the exact rays one pixel apart: the ray field is smooth, so this
        stays within 1e-3 px of the exact model (checked in the tests).
        """
        rays = self.pixel_rays()
        # Sample k of a pixel lies between the centres left[k] and left[k] + 1 of the three
        # around it (0: the previous pixel), at the fraction frac[k] from the first; the
        # blend is horizontal first, as a bilinear interpolation reads. np.take, not fancy
        # indexing: several times faster on these small inner axes.
        frac = self.offsets_px + 1.0
        left = np.floor(frac).astype(np.intp)
        frac = frac - left
        fu, fv = frac[None, None, :, None], frac[None, :, None, None]
        around = np.arange(3)
        index = (v[:, None] + around)[:, :, None] * rays.shape[1] + \
            (u[:, None] + around)[:, None, :]
        nb = np.take(rays.reshape(-1, 2), index, axis=0)
        rows = np.take(nb, left, axis=2) * (1 - fu) + np.take(nb, left + 1, axis=2) * fu
        return np.take(rows, left, axis=1) * (1 - fv) + np.take(rows, left + 1, axis=1) * fv


@dataclass(frozen=True, eq=False)
class PlateTexture:
    """A board plate as texels of uniform albedo, ringed by one texel of background.

    Texel ``(iy, ix)`` of ``labels`` holds the board points with ``floor(x * texels_per_mm)
    + offset == ix`` (and so for y); the first and last rows and columns are the background
    around the plate. ``albedo[labels]`` is the grey, 0..1; the background has its own label,
    the last, even where a texel's grey equals it.

    Attributes
    ----------
    labels : (ny + 2, nx + 2) uint8
    albedo : (L + 1,) float, the background's last
    texels_per_mm : float
    offset : int
    """

    labels: NDArray[np.uint8]
    albedo: Array
    texels_per_mm: float
    offset: int

    @classmethod
    def from_labels(cls, plate: NDArray[np.uint8], albedo: Array, origin_mm: float,
                    texels_per_mm: float, background: float) -> PlateTexture:
        """The texture of a plate of labels (ny, nx) into ``albedo`` whose texel (0, 0)
        starts at board point ``(origin_mm, origin_mm)``, a whole number of texels from 0."""
        if len(albedo) > 255:
            raise ValueError("a plate texture holds at most 255 albedos")
        labels = np.full((plate.shape[0] + 2, plate.shape[1] + 2), len(albedo), np.uint8)
        labels[1:-1, 1:-1] = plate
        offset = 1 - int(round(origin_mm * texels_per_mm))
        return cls(labels, np.append(np.asarray(albedo, float), background),
                   float(texels_per_mm), offset)

    @property
    def background(self) -> int:
        """The label of the background, beyond the plate."""
        return len(self.albedo) - 1

    def index(self, x_mm: Array, y_mm: Array, valid: NDArray[np.bool_]) -> NDArray[np.intp]:
        """Flat texel index (row * columns + column) of board points (any shape, mm); the
        background ring where not ``valid`` or off the plate."""
        ny, nx = self.labels.shape
        flat = None
        for c, n in ((y_mm, ny), (x_mm, nx)):
            with np.errstate(invalid="ignore", over="ignore"):
                i = np.floor(c * self.texels_per_mm)
            i += self.offset
            # Only a ray along the plane gives NaN (0 / 0), and it is not valid.
            np.clip(i, 0, n - 1, out=i)
            i = np.where(valid, i, 0.0).astype(np.intp)
            flat = i if flat is None else flat * nx + i
        assert flat is not None  # at least one axis
        return flat

    def _integrals(self) -> tuple[NDArray, NDArray]:
        """Summed-area tables of the labels and of their squares, (ny + 3, nx + 3), cached."""
        cached = self.__dict__.get("_sat")
        if cached is None:
            lab = self.labels.astype(np.int64)
            dtype = np.int32 if lab.size * self.background**2 < 2**31 else np.int64
            cached = tuple(np.pad(np.cumsum(np.cumsum(a, 0), 1), ((1, 0), (1, 0)))
                           .astype(dtype) for a in (lab, lab * lab))
            object.__setattr__(self, "_sat", cached)
        return cached

    def uniform(self, low: NDArray[np.intp], high: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Whether each box of texels from flat index ``low`` to ``high`` (its first and last
        corners, :meth:`index`) holds one label only."""
        sums, squares = self._integrals()
        nx = self.labels.shape[1]
        iy0, ix0 = np.divmod(low, nx)
        iy1, ix1 = np.divmod(high, nx)
        w = nx + 1  # the tables' row length
        corners = ((iy1 + 1) * w + ix1 + 1, iy0 * w + ix1 + 1, (iy1 + 1) * w + ix0, iy0 * w + ix0)

        def box(table: NDArray) -> NDArray[np.int64]:
            a, b, c, d = (np.take(table, k).astype(np.int64) for k in corners)
            return a - b - c + d

        n = (iy1 - iy0 + 1) * (ix1 - ix0 + 1)
        label = np.take(self.labels, low).astype(np.int64)
        # n labels summing to n l with squares summing to n l^2 have no spread: all are l.
        return (box(sums) == n * label) & (box(squares) == n * label * label)


def _board_points(H: Array, rays: Array) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Board x, y (mm) of rays (..., 2) through ``H`` (normalised ray -> board, homogeneous),
    and whether the plane lies in front along each ray."""
    hx = H[0, 0] * rays[..., 0] + H[0, 1] * rays[..., 1] + H[0, 2]
    hy = H[1, 0] * rays[..., 0] + H[1, 1] * rays[..., 1] + H[1, 2]
    hw = H[2, 0] * rays[..., 0] + H[2, 1] * rays[..., 1] + H[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return hx / hw, hy / hw, hw > 0


def _all3(a: NDArray) -> NDArray:
    """(h, w): the minimum of each 3 x 3 neighbourhood of a (h + 2, w + 2) array."""
    rows = np.minimum(np.minimum(a[:-2], a[1:-1]), a[2:])
    return np.minimum(np.minimum(rows[:, :-2], rows[:, 1:-1]), rows[:, 2:])


def _any3(a: NDArray) -> NDArray:
    """(h, w): the maximum of each 3 x 3 neighbourhood of a (h + 2, w + 2) array."""
    rows = np.maximum(np.maximum(a[:-2], a[1:-1]), a[2:])
    return np.maximum(np.maximum(rows[:, :-2], rows[:, 1:-1]), rows[:, 2:])


def render_plate(rays: RayMap, T_cam_board: Array, texture: PlateTexture,
                 window: tuple[int, int, int, int],
                 occluders: tuple[Occluder, ...] = ()) -> Array:
    """(v1 - v0, u1 - u0) albedo of the pixels of ``window = (u0, u1, v0, v1)``, 0..1.

    Each pixel is the mean albedo of its S x S samples (module docstring): the plate's
    texel, an occluder's grey where one covers the plate, the background off the plate or
    where the plane is behind the camera.
    """
    u0, u1, v0, v1 = window
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    # p_cam = [r1 r2 t] (x, y, 1) = lambda (ray, 1): its inverse takes a ray to the board,
    # with 1 / lambda as the homogeneous coordinate.
    H = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t]))
    centres = rays.pixel_rays()[v0:v1 + 2, u0:u1 + 2]
    x, y, valid = _board_points(H, centres)
    texel = texture.index(x, y, valid)
    ny, nx = texture.labels.shape
    iy, ix = np.divmod(texel, nx)
    low, high = _all3(iy) * nx + _all3(ix), _any3(iy) * nx + _any3(ix)
    uniform = _all3(valid) & texture.uniform(low, high)
    label = np.take(texture.labels, low)
    on_plate = label != texture.background
    value = np.take(texture.albedo, label)
    for occ in occluders:
        along, across = occ.frame(x, y)
        half_l, half_w = occ.size_mm[0] / 2, occ.size_mm[1] / 2
        with np.errstate(invalid="ignore"):
            inside = _all3((np.abs(along) <= half_l) & (np.abs(across) <= half_w))
            beyond = (_all3(along > half_l) | _all3(along < -half_l) |
                      _all3(across > half_w) | _all3(across < -half_w))
        uniform &= inside | beyond
        value = np.where(inside & on_plate, occ.grey, value)
    pv, pu = np.nonzero(~uniform)
    if pv.size:
        value[pv, pu] = _sampled(rays, H, texture, occluders, u0 + pu, v0 + pv)
    return value


def _sampled(rays: RayMap, H: Array, texture: PlateTexture, occluders: tuple[Occluder, ...],
             u: NDArray[np.intp], v: NDArray[np.intp]) -> Array:
    """(N,) mean albedo of the samples of pixels ``(u, v)``, each sample cast."""
    x, y, valid = _board_points(H, rays.sample_rays(u, v))
    label = np.take(texture.labels, texture.index(x, y, valid))
    albedo = np.take(texture.albedo, label)
    on_plate = label != texture.background
    for occ in occluders:
        with np.errstate(invalid="ignore"):
            albedo = np.where(occ.covers(x, y) & on_plate, occ.grey, albedo)
    return albedo.reshape(len(u), -1).mean(axis=1)
