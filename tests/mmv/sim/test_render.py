"""mmv.sim.render against the renderer it replaced, which cast every sample of every pixel.

The reference below is that renderer (mmv/sim/world.py before issue 14): each of a pixel's
S x S samples is intersected with the board plane, coloured by the analytic chessboard rule
or the ChArUco texture's nearest texel, and covered by the occluders; a pixel is their mean.
The fast renderer samples only the pixels whose colour is not fixed by the texels around
them, so the two must agree everywhere to rounding.
"""

import numpy as np
import pytest

from mmv.calibration.geometry import T_base_end_from_angles, invert
from mmv.sim.arm import camera_in_board
from mmv.sim.arm_protocol import ArmProtocol
from mmv.sim.render import Occluder, render_plate
from mmv.sim.world import BACKGROUND, BLACK, TEXTURE_PX_PER_SQUARE, WHITE, Scene, SimConfig

# The stated tolerance, grey levels of 255: the renders agree to rounding (about 1e-13).
SAME_GREY = 1e-3
# A lens far stronger than the default (-0.25, 0.1): 17 % barrel at the image corners.
STRONG_DIST = (-0.45, 0.25, 0.002, -0.001, -0.05)
SMALL = dict(image_size=(480, 384), K=((380.0, 0.0, 239.5), (0.0, 380.0, 191.5), (0.0, 0.0, 1.0)),
             distance_mm=400.0)


def reference_render(scene: Scene, T_cb, window, occluders=()):
    """(v1 - v0, u1 - u0) albedo of the window, every sample of every pixel cast."""
    cfg, S = scene.config, scene.rays.supersample
    u0, u1, v0, v1 = window
    rays = scene.rays.pixel_rays()
    offsets = (np.arange(S) + 0.5) / S - 0.5
    fu = (np.arange(u0, u1)[:, None] + offsets).ravel() + 1.0
    fv = (np.arange(v0, v1)[:, None] + offsets).ravel() + 1.0
    iu, iv = np.floor(fu).astype(int), np.floor(fv).astype(int)
    au, av = (fu - iu)[None, :, None], (fv - iv)[:, None, None]
    r = ((rays[iv][:, iu] * (1 - au) + rays[iv][:, iu + 1] * au) * (1 - av) +
         (rays[iv + 1][:, iu] * (1 - au) + rays[iv + 1][:, iu + 1] * au) * av)
    R, t = T_cb[:3, :3], T_cb[:3, 3]
    n = R[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (n @ t) / (r[..., 0] * n[0] + r[..., 1] * n[1] + n[2])
        p = np.stack([r[..., 0] * lam, r[..., 1] * lam, lam], -1) - t
        x, y = p @ R[:, 0], p @ R[:, 1]
        px0, px1, py0, py1 = scene.plate_mm
        on_plate = (lam > 0) & (x > px0) & (x < px1) & (y > py0) & (y < py1)
        s = cfg.square_mm
        if scene.board.type == "chessboard":
            cols, rows = cfg.inner_corners
            in_pattern = (x > -s) & (x < cols * s) & (y > -s) & (y < rows * s)
            black = (np.floor(x / s) + np.floor(y / s)) % 2 == 0
            albedo = np.where(in_pattern & black, BLACK, WHITE)
        else:
            texture = scene.charuco_texture()
            x0, x1, y0, y1 = scene.pattern_mm
            inside = on_plate & (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
            per_mm = TEXTURE_PX_PER_SQUARE / s
            j = np.minimum(np.floor(x[inside] * per_mm).astype(int), texture.shape[1] - 1)
            i = np.minimum(np.floor(y[inside] * per_mm).astype(int), texture.shape[0] - 1)
            albedo = np.full(x.shape, WHITE)
            albedo[inside] = BLACK + (WHITE - BLACK) * (texture[i, j] / 255.0)
        for occ in occluders:
            albedo = np.where(occ.covers(x, y), occ.grey, albedo)
    sample = np.where(on_plate, albedo, BACKGROUND)
    return sample.reshape(v1 - v0, S, u1 - u0, S).mean(axis=(1, 3))


def _pan_tilt_views(scene, n, seed):
    rng = np.random.default_rng(seed)
    return [scene.T_cam_board(T_base_end_from_angles(*np.radians(rng.uniform(-12, 20, 2))))
            for _ in range(n)]


def _arm_views(scene, n, seed):
    protocol = ArmProtocol(scene.config, scene, np.random.default_rng(seed))
    return [protocol.station().T_cam_board for _ in range(n)]


def _assert_same(scene, T_cb, occluders=()):
    window = scene.window(T_cb)
    fast = render_plate(scene.rays, T_cb, scene.plate_texture(), window, occluders)
    slow = reference_render(scene, T_cb, window, occluders)
    np.testing.assert_allclose(255 * fast, 255 * slow, rtol=0, atol=SAME_GREY)
    return fast


@pytest.mark.parametrize("config,views", [
    (SimConfig(), _pan_tilt_views),
    (SimConfig(dist=STRONG_DIST), _pan_tilt_views),
    (SimConfig(inner_corners=(9, 6), board_roll_deg=33.0), _pan_tilt_views),
    (SimConfig(board_type="charuco"), _pan_tilt_views),
    (SimConfig(board_type="charuco", arm=True, arm_tilt_deg=60.0, dist=STRONG_DIST, **SMALL),
     _arm_views),
    (SimConfig(inner_corners=(8, 6), square_mm=25.0, arm=True), _arm_views),
], ids=["chessboard", "strong-distortion", "rolled-9x6", "charuco", "charuco-arm-tilted",
        "arm-8x6"])
def test_the_fast_renderer_is_the_reference(config, views):
    scene = Scene(config)
    for T_cb in views(scene, 3, seed=4):
        _assert_same(scene, T_cb)


@pytest.mark.parametrize("board_type", ["chessboard", "charuco"])
def test_occluded_views_are_the_reference(board_type):
    scene = Scene(SimConfig(board_type=board_type, occlusion=1.0, occluders=2))
    rng = np.random.default_rng(6)
    for T_cb in _pan_tilt_views(scene, 3, seed=6):
        occluders = scene.draw_occluders(rng)
        fast = _assert_same(scene, T_cb, occluders)
        assert np.isin(np.round(fast, 12), np.round([o.grey for o in occluders], 12)).any()


def test_an_occluder_corner_between_the_pixel_centres():
    # A small occluder whose corners poke between pixel centres: the nine centres around a
    # pixel lie outside it on different sides, yet its samples may not.
    scene = Scene(SimConfig(image_noise=0.0))
    T_cb = scene.T_cam_board(T_base_end_from_angles(0.0, 0.0))
    occluders = tuple(Occluder((45.0 + 7.3 * k, 60.0 + 3.1 * k), (1.3, 0.9), 30.0 * k, 0.5)
                      for k in range(6))
    _assert_same(scene, T_cb, occluders)


def test_a_grazing_view_where_the_plane_passes_behind_the_camera():
    # At 80 deg from the normal the window reaches past the plane's horizon: those rays
    # never meet the board and must stay background.
    scene = Scene(SimConfig())
    T_cb = invert(camera_in_board(np.radians(80.0), 0.3, 0.2, scene.centre_board_mm, 350.0))
    assert scene.visible_pose(T_cb, 0.0)
    window = scene.window(T_cb)
    u0, u1, v0, v1 = window
    rays = scene.rays.pixel_rays()[v0 + 1:v1 + 1, u0 + 1:u1 + 1]
    n, t = T_cb[:3, 2], T_cb[:3, 3]
    assert np.any((rays[..., 0] * n[0] + rays[..., 1] * n[1] + n[2]) * (n @ t) <= 0)
    _assert_same(scene, T_cb)


def test_whole_images_are_the_reference_pixel_for_pixel():
    # Blur, noise and rounding come after the renders, which agree: so do the 8-bit images.
    import cv2

    for config in (SimConfig(), SimConfig(board_type="charuco", **SMALL)):
        scene = Scene(config)
        T_cb = _pan_tilt_views(scene, 1, seed=2)[0]
        u0, u1, v0, v1 = scene.window(T_cb)
        w, h = scene.camera.image_size
        optical = np.full((h, w), BACKGROUND)
        optical[v0:v1, u0:u1] = reference_render(scene, T_cb, (u0, u1, v0, v1))
        optical = cv2.GaussianBlur(optical, (0, 0), config.blur_px)
        reference = scene.sensor(optical, np.random.default_rng(1))
        np.testing.assert_array_equal(scene.render_pose(T_cb, np.random.default_rng(1)),
                                      reference)
