"""Textured scenes of known geometry for the measure triples: what ``mmv measure --scene``
measures, with every pixel's true depth.

A scene is flat textured rectangles (:class:`Surface`) in the base frame: walls, planes at
several depths, the faces of a box, the calibration board itself. A view renders the nearest
surface along each sample ray (S x S samples per pixel through the distorted lens, as the
board renderer, :mod:`mmv.sim.render`), then the same optics blur and sensor noise
(:meth:`mmv.sim.world.Scene.sensor`). Each surface's albedo is a texture drawn from the
scene's seed: band-limited noise whose blobs are a few pixels across at the surface's depth
(what a feature detector finds), or scattered discs. The depth map of a view is the
camera-frame z, mm, of the surface at each pixel centre.

Named scenes (:data:`SCENES`) are placed from the camera's home pose (pitch = yaw = 0): along
its optical axis, in its image's directions, so that every measure triple sees them.
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from mmv.errors import InputError
from mmv.sim.render import RayMap

Array = NDArray[np.float64]

TEXTURES = ("blobs", "fine", "dots")
# Texels per side of a surface's texture image; the texture repeats beyond it.
TEXTURE_TEXELS = 1024


@dataclass(frozen=True)
class Surface:
    """A textured rectangle in the base frame.

    Attributes
    ----------
    name : what it is ("wall", "box front", ...).
    centre_mm : (3,) its centre, base frame.
    u_axis, v_axis : (3,) unit directions of its sides, base frame; its normal u x v.
    half_mm : (half length along u, half length along v).
    texture : one of :data:`TEXTURES`, or "board" (the calibration board's print).
    texel_mm : the texture's texel size on the surface.
    seed : the texture's seed.
    """

    name: str
    centre_mm: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]
    half_mm: tuple[float, float]
    texture: str
    texel_mm: float
    seed: int

    def json(self) -> dict:
        """The surface as truth.json records it."""
        return {"name": self.name, "centre_mm": list(self.centre_mm),
                "u_axis": list(self.u_axis), "v_axis": list(self.v_axis),
                "half_mm": list(self.half_mm), "texture": self.texture,
                "texel_mm": self.texel_mm}


def texture_image(kind: str, seed: int, texels: int = TEXTURE_TEXELS) -> NDArray[np.float32]:
    """(texels, texels) albedo 0.03..0.97 of a texture kind (:data:`TEXTURES`), drawn from
    ``seed``: "blobs" band-limited noise of blobs about 6 texels across, "fine" of about 3,
    "dots" dark and light discs 3-12 texels across on mid grey."""
    rng = np.random.default_rng(seed)
    if kind in ("blobs", "fine"):
        scales = (1.5, 3.0, 6.0) if kind == "blobs" else (0.8, 1.5, 3.0)
        image = np.zeros((texels, texels), np.float32)
        f = np.fft.fftfreq(texels)
        f2 = f[:, None] ** 2 + f[None, :] ** 2
        for sigma in scales:
            # A Gaussian blur of white noise, periodic (through the FFT), so that the texture
            # repeats without a seam.
            noise = np.fft.fft2(rng.normal(size=(texels, texels)))
            layer = np.real(np.fft.ifft2(noise * np.exp(-2 * (np.pi * sigma) ** 2 * f2)))
            image += (layer / layer.std()).astype(np.float32)
    elif kind == "dots":
        image = np.full((texels, texels), 0.0, np.float32)
        count = texels * texels // 60
        centres = rng.uniform(0, texels, (count, 2))
        radii = rng.uniform(1.5, 6.0, count)
        values = rng.choice([-1.0, 1.0], count)
        canvas = image.copy()
        for (x, y), r, v in zip(centres, radii, values):
            cv2.circle(canvas, (int(x), int(y)), int(round(r)), float(v), -1, cv2.LINE_AA)
        image = cv2.GaussianBlur(canvas, (0, 0), 0.7)
    else:
        raise InputError(f"texture {kind!r} is not one of {', '.join(TEXTURES)}")
    image -= image.mean()
    image /= max(float(np.abs(image).max()), 1e-9)
    # Each surface a little brighter or darker than the next, as real ones are.
    mean = 0.5 + rng.uniform(-0.12, 0.12)
    return (mean + 0.35 * image).astype(np.float32)


def vec3(a) -> tuple[float, float, float]:
    """Three numbers as a tuple of floats (a surface's record)."""
    x, y, z = (float(v) for v in a)
    return x, y, z


def _frame(R_base_cam: Array) -> tuple[Array, Array, Array]:
    """The home camera's right (image +u), down (+v) and forward (optical axis) in base."""
    return R_base_cam[:, 0], R_base_cam[:, 1], R_base_cam[:, 2]


def _facing(name: str, centre: Array, right: Array, down: Array, half: tuple[float, float],
            texture: str, texel_mm: float, seed: int) -> Surface:
    return Surface(name, vec3(centre), vec3(right), vec3(down),
                   (float(half[0]), float(half[1])), texture, float(texel_mm), seed)


def texel_for(distance_mm: float, focal_px: float, texels_per_px: float = 1.0) -> float:
    """The texel size, mm, that images at ``texels_per_px`` texels per pixel at
    ``distance_mm``: a texture whose blobs stay a few pixels across wherever it stands."""
    return distance_mm / focal_px / texels_per_px


def build_scene(name: str, T_base_cam_home: Array, distance_mm: float, focal_px: float,
                seed: int, texture: str = "blobs",
                board_surface: Surface | None = None) -> tuple[Surface, ...]:
    """The surfaces of the named scene (:data:`SCENES`) about the camera's home pose.

    ``distance_mm`` sets its depth: the wall's (``wall``), the farthest plane's (``planes``),
    the board's (``box``, which stands a box in front of ``board_surface``).
    """
    R, t = T_base_cam_home[:3, :3], T_base_cam_home[:3, 3]
    right, down, forward = _frame(R)
    rng = np.random.default_rng(seed)

    def seed_of() -> int:
        return int(rng.integers(2**31))

    big = 4.0 * distance_mm  # beyond any view's field at that depth
    if name == "wall":
        return (_facing("wall", t + distance_mm * forward, right, down, (big, big), texture,
                        texel_for(distance_mm, focal_px), seed_of()),)
    if name == "planes":
        out = []
        # Three planes side by side at 1/2, 3/4 and the whole distance, then a wall behind.
        for k, (frac, side) in enumerate(((0.5, -1.0), (0.75, 0.0), (1.0, 1.0))):
            z = frac * distance_mm
            half = 0.2 * z
            centre = t + z * forward + side * 0.42 * z * right
            out.append(_facing(f"plane {k + 1} at {z:.0f} mm", centre, right, down,
                               (half, 1.5 * half), texture, texel_for(z, focal_px), seed_of()))
        wall_z = 1.5 * distance_mm
        out.append(_facing("wall", t + wall_z * forward, right, down, (4 * wall_z, 4 * wall_z),
                           texture, texel_for(wall_z, focal_px), seed_of()))
        return tuple(out)
    if name == "box":
        if board_surface is None:
            raise InputError("the box scene stands in front of the board: give its surface")
        board_centre = np.array(board_surface.centre_mm)
        normal = np.cross(board_surface.u_axis, board_surface.v_axis)
        normal = normal if normal @ forward < 0 else -normal  # towards the camera
        size = 0.25 * distance_mm  # the box's side
        # The box stands a tenth of the distance in front of the board, to its right.
        centre = board_centre + (0.1 * distance_mm + size / 2) * normal + \
            0.3 * distance_mm * right
        front_z = distance_mm - 0.1 * distance_mm - size
        u, v = np.array(board_surface.u_axis), np.array(board_surface.v_axis)
        faces = (("box front", centre + size / 2 * normal, u, v),
                 ("box left side", centre - size / 2 * u, normal, v),
                 ("box right side", centre + size / 2 * u, -normal, v),
                 ("box top", centre - size / 2 * v, u, normal),
                 ("box bottom", centre + size / 2 * v, u, -normal))
        texel = texel_for(front_z, focal_px)
        out = [Surface(n, vec3(c), vec3(a), vec3(b), (size / 2, size / 2), texture, texel,
                       seed_of())
               for n, c, a, b in faces]
        wall_z = distance_mm + 300.0
        out.append(board_surface)
        out.append(_facing("wall", t + wall_z * forward, right, down, (4 * wall_z, 4 * wall_z),
                           texture, texel_for(wall_z, focal_px), seed_of()))
        return tuple(out)
    raise InputError(f"scene {name!r} is not one of {', '.join(SCENES)}")


SCENES = ("wall", "planes", "box")


class SceneRenderer:
    """Renders views of a scene's surfaces: albedo per pixel and the depth map.

    ``board_albedo(x_mm, y_mm)`` gives the board print's albedo at board-frame points, for a
    surface whose texture is "board"; ``board_T`` is that surface's ``T_base_board``.
    """

    def __init__(self, rays: RayMap, surfaces: tuple[Surface, ...], board_albedo=None) -> None:
        self.rays = rays
        self.surfaces = surfaces
        self.board_albedo = board_albedo
        self._textures = {s.seed: texture_image(s.texture, s.seed) for s in surfaces
                          if s.texture != "board"}

    def _hits(self, d: Array, T_cam_base: Array) -> tuple[Array, NDArray[np.intp], Array, Array]:
        """For rays ``d`` (N, 3) in the camera frame (z = 1): the nearest surface's depth z,
        its index (-1: none), and the hit's coordinates along u and v."""
        n = len(d)
        best = np.full(n, np.inf)
        which = np.full(n, -1, np.intp)
        su = np.zeros(n)
        sv = np.zeros(n)
        R, t = T_cam_base[:3, :3], T_cam_base[:3, 3]
        for k, s in enumerate(self.surfaces):
            c = R @ np.array(s.centre_mm) + t
            u, v = R @ np.array(s.u_axis), R @ np.array(s.v_axis)
            normal = np.cross(u, v)
            denom = d @ normal
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = (c @ normal) / denom
            p = d * lam[:, None] - c
            a, b = p @ u, p @ v
            hit = (lam > 1.0) & (np.abs(a) <= s.half_mm[0]) & (np.abs(b) <= s.half_mm[1]) & \
                (lam < best)
            best[hit], which[hit], su[hit], sv[hit] = lam[hit], k, a[hit], b[hit]
        return best, which, su, sv

    def _albedo(self, which: NDArray[np.intp], su: Array, sv: Array) -> Array:
        out = np.full(len(which), 0.35)
        for k, s in enumerate(self.surfaces):
            on = which == k
            if not on.any():
                continue
            if s.texture == "board":
                out[on] = self.board_albedo(su[on] + s.half_mm[0], sv[on] + s.half_mm[1])
                continue
            out[on] = _bilinear(self._textures[s.seed], su[on] / s.texel_mm,
                                sv[on] / s.texel_mm)
        return out

    def render(self, T_cam_base: Array) -> tuple[Array, NDArray[np.float32]]:
        """(H, W) albedo 0..1 (each pixel the mean of its S x S samples) and (H, W) depth,
        mm (camera z of the surface at the pixel centre; inf where none)."""
        w, h = self.rays.camera.image_size
        uu, vv = np.meshgrid(np.arange(w), np.arange(h))
        u, v = uu.ravel(), vv.ravel()
        samples = self.rays.sample_rays(u, v)  # (N, S, S, 2)
        S = samples.shape[1]
        d = np.concatenate([samples.reshape(-1, 2), np.ones((samples[..., 0].size, 1))], 1)
        _, which, su, sv = self._hits(d, T_cam_base)
        albedo = self._albedo(which, su, sv).reshape(h * w, S * S).mean(axis=1).reshape(h, w)
        centres = self.rays.pixel_rays()[1:h + 1, 1:w + 1].reshape(-1, 2)
        depth, _, _, _ = self._hits(np.concatenate([centres, np.ones((len(centres), 1))], 1),
                                    T_cam_base)
        return albedo, depth.reshape(h, w).astype(np.float32)


def _bilinear(texture: NDArray[np.float32], x: Array, y: Array) -> Array:
    """The periodic ``texture`` at texel coordinates (x, y), bilinear (texel centres at
    whole coordinates)."""
    n = texture.shape[0]
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    i0, j0 = x0.astype(np.int64) % n, y0.astype(np.int64) % n
    i1, j1 = (i0 + 1) % n, (j0 + 1) % n
    top = texture[j0, i0] * (1 - fx) + texture[j0, i1] * fx
    bottom = texture[j1, i0] * (1 - fx) + texture[j1, i1] * fx
    return top * (1 - fy) + bottom * fy
