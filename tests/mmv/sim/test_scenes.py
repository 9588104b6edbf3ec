"""Textured scenes of known geometry (mmv/sim/scenes.py): what they render, and the depth
each pixel truly has."""

import json

import numpy as np
import pytest

from mmv.calibration.geometry import T_base_end_from_angles, invert
from mmv.calibration.scene import detect_features
from mmv.cli.simulate import SCENE_NAMES, TEXTURE_NAMES
from mmv.errors import InputError
from mmv.sim import scenes
from mmv.sim.world import Scene, SimConfig
from mmv.sim.writer import simulate_session


def test_the_cli_names_the_simulators_scenes_and_textures():
    assert SCENE_NAMES == scenes.SCENES and TEXTURE_NAMES == scenes.TEXTURES


def test_a_wall_facing_the_home_camera_is_at_its_distance_in_every_pixel():
    scene = Scene(SimConfig(scene="wall", scene_distance_mm=900.0))
    image, depth = scene.scene_image(T_base_end_from_angles(0.0, 0.0))
    np.testing.assert_allclose(depth, 900.0, rtol=1e-6)
    assert image.shape == (576, 720) and 0.02 < image.min() < image.max() < 0.98


def test_the_depth_map_is_where_the_surfaces_are():
    # Turned away from home, a pixel's depth is its ray's hit on the nearest surface: the
    # point at that depth along the pixel's ray lies on one of the scene's planes.
    scene = Scene(SimConfig(scene="planes", scene_distance_mm=1000.0))
    T_base_end = T_base_end_from_angles(np.radians(6.0), np.radians(-8.0))
    _, depth = scene.scene_image(T_base_end)
    T_base_cam = T_base_end @ scene.X
    rays = scene.rays.pixel_rays()[1:-1, 1:-1]
    rng = np.random.default_rng(0)
    for v, u in zip(rng.integers(0, 576, 50), rng.integers(0, 720, 50)):
        p_cam = np.array([*rays[v, u], 1.0]) * depth[v, u]
        p = T_base_cam[:3, :3] @ p_cam + T_base_cam[:3, 3]
        off = [abs(np.dot(p - np.array(s.centre_mm), np.cross(s.u_axis, s.v_axis)))
               for s in scene.scene_surfaces()]
        assert min(off) < 1e-3  # mm: the map is float32


@pytest.mark.parametrize("texture", scenes.TEXTURES)
def test_every_texture_gives_features_to_measure(texture):
    scene = Scene(SimConfig(scene="wall", scene_distance_mm=800.0, scene_texture=texture))
    image, _ = scene.scene_image(T_base_end_from_angles(0.0, 0.0))
    sensed = scene.sensor(image, np.random.default_rng(0))
    assert len(detect_features(sensed, scene.camera)) > 1000


def test_a_scene_session_writes_its_geometry_and_a_depth_map_per_measure_view(tmp_path):
    config = SimConfig(groups=1, measure_triples=1, scene="box", seed=3)
    truth = simulate_session(config, tmp_path)
    record = json.loads((tmp_path / "truth.json").read_text())["scene"]
    assert record == truth["scene"]
    assert record["name"] == "box" and {s["name"] for s in record["surfaces"]} >= {
        "board", "wall", "box front"}
    assert sorted(record["depth_maps"]) == [f"images/m00_s{k}.png" for k in range(3)]
    synthetic_views = json.loads((tmp_path / "dataset.json").read_text())["measure"][0]
    for station, (image, path) in zip(synthetic_views["stations"],
                                      sorted(record["depth_maps"].items())):
        assert station["image"] == image
        depth = np.load(tmp_path / path)
        assert depth.shape == (576, 720) and depth.dtype == np.float32
        assert np.all(np.isfinite(depth)) and 100 < depth.min() < depth.max() < 2000


@pytest.mark.parametrize("changes,match", [
    (dict(scene="forest"), "scene must be one of wall, planes, box"),
    (dict(scene="wall", scene_texture="plaid"), "scene_texture must be one of"),
    (dict(scene="wall", arm=True), "a scene is rendered in a pan/tilt session"),
    (dict(scene="wall", scene_distance_mm=50.0), "scene_distance_mm must be in"),
])
def test_scenes_are_checked(changes, match):
    with pytest.raises(InputError, match=match):
        SimConfig(**changes)


def test_the_scene_is_placed_about_the_home_camera():
    scene = Scene(SimConfig(scene="wall", scene_distance_mm=700.0))
    (wall,) = scene.scene_surfaces()
    T_home = invert(T_base_end_from_angles(0.0, 0.0) @ scene.X)
    centre = T_home[:3, :3] @ np.array(wall.centre_mm) + T_home[:3, 3]
    np.testing.assert_allclose(centre, [0.0, 0.0, 700.0], atol=1e-9)
