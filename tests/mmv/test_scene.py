"""``mmv measure --scene``: a simulated scene's points against its true depth, their claimed
sigma against their error, and the files they are written to."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.cli import main
from mmv.formats.calibration_file import load_calibration
from mmv.formats.dataset import load_dataset
from mmv.formats.files import write_json_atomic
from mmv.measure import measure_dataset
from mmv.scene import SceneOptions
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session
from tests.mmv.formats.test_schema import validator


def _calibration(path: Path, X, camera: dict) -> Path:
    write_json_atomic(path, {"format": "mmv-calibration/1", "method": "truth",
                             "hand_eye": {"R": X[:3, :3].tolist(), "t_mm": X[:3, 3].tolist()},
                             "camera": camera, "groups": []})
    return path


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    """One measure triple of a textured wall at 800 mm (no board in its views), with the
    true X."""
    root = tmp_path_factory.mktemp("wall")
    config = SimConfig(groups=1, measure_triples=1, scene="wall", scene_distance_mm=800.0,
                       seed=4)
    truth = simulate_session(config, root)
    return root, truth, _calibration(root / "true.json", np.array(config.true_hand_eye()),
                                     truth["camera"])


def _true_depth(root: Path, truth: dict, image: str, pixel: np.ndarray) -> np.ndarray:
    depth = np.load(root / truth["scene"]["depth_maps"][image])
    u, v = np.round(pixel[:, 0]).astype(int), np.round(pixel[:, 1]).astype(int)
    return depth[v, u]


def test_a_walls_points_are_at_its_depth_within_their_claimed_sigma(wall):
    root, truth, cal = wall
    run = measure_dataset(load_dataset(root), load_calibration(cal), scene=SceneOptions())
    (sp,) = run.scenes
    assert not run.triples[0].ok  # no board in these views
    assert len(sp.xyz_mm) >= 500
    err = sp.depth_mm - _true_depth(root, truth, "images/m00_s0.png", sp.pixel)
    z = err / sp.depth_sigma_mm
    # Their sigma says what their error is (the features' noise estimated from the
    # residuals), and a mismatch that got through is rare.
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.5
    assert np.mean(np.abs(z) > 5) < 0.01
    assert sp.matched >= len(sp.xyz_mm) and sp.features[0] > sp.matched
    # Every point is the first view's feature, on the ray of its pixel.
    np.testing.assert_allclose(sp.q_px[0], sp.pixel)


def test_measure_scene_writes_scene_points_and_a_cloud_with_sigma(wall, tmp_path):
    root, _, cal = wall
    out, ply = tmp_path / "m.json", tmp_path / "cloud.ply"
    r = CliRunner().invoke(main, ["measure", str(root), "--calibration", str(cal), "--scene",
                                  "-o", str(out), "--ply", str(ply)])
    assert r.exit_code == 0, r.output
    assert "Scene points" in r.output and "refused by a third view" in r.output
    record = json.loads(out.read_text())
    assert not list(validator("measurement").iter_errors(record))
    triple = record["triples"][0]
    assert triple["points_mm"] is None and triple["failure"]  # the board fields say so
    points = triple["scene_points"]
    assert len(points) == triple["scene"]["points"] >= 500
    assert set(points[0]) == {"xyz_mm", "sigma_mm", "pixel", "views"}
    assert points[0]["views"] == 3 and all(s > 0 for s in points[0]["sigma_mm"])
    header = ply.read_bytes().split(b"end_header")[0].decode()
    assert f"element vertex {len(points)}" in header
    for field in ("red", "sigma_x", "sigma_y", "sigma_z", "group"):
        assert f" {field}\n" in header


def test_scene_options_need_scene(wall, tmp_path):
    root, _, cal = wall
    r = CliRunner().invoke(main, ["measure", str(root), "--calibration", str(cal),
                                  "--max-depth-sigma", "0.1", "-o", str(tmp_path / "m.json")])
    assert r.exit_code == 2 and "--max-depth-sigma: for --scene and --pixel only" in r.output
    r = CliRunner().invoke(main, ["measure", str(root), "--calibration", str(cal), "--scene",
                                  "--depth-range-mm", "900,300", "-o", str(tmp_path / "m.json")])
    assert r.exit_code == 2 and "must be 0 < NEAR < FAR" in r.output


def test_marked_pixels_give_points_and_the_distance_between_them(wall, tmp_path):
    from mmv.calibration.camera import undistort_exact

    root, truth, cal = wall
    out = tmp_path / "m.json"
    r = CliRunner().invoke(main, ["measure", str(root), "--calibration", str(cal),
                                  "--pixel", "250,200", "--pixel", "480,380", "--pixel", "3,3",
                                  "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "distance 0-1:" in r.output and "2: pixel (3, 3): not measured" in r.output
    record = json.loads(out.read_text())
    assert not list(validator("measurement").iter_errors(record))
    triple = record["triples"][0]
    marked, (distance,) = triple["pixels"], triple["distances"]
    assert [p["failure"] == "" for p in marked] == [True, True, False]
    assert marked[0]["views"] == 3 and distance["from"] == 0 and distance["to"] == 1
    # The truth: each pixel's ray at the depth the renderer drew there, from the first
    # view's true pose; the distance is within a few of its claimed sigma (the bench,
    # eval/bench_scene.py, measures how often within two).
    dataset = load_dataset(root)
    T = dataset.measure[0][0].T_base_end @ load_calibration(cal).X
    depth = np.load(root / truth["scene"]["depth_maps"]["images/m00_s0.png"])
    pixels = np.array([[250.0, 200.0], [480.0, 380.0]])
    rays = np.concatenate([undistort_exact(pixels, dataset.camera), np.ones((2, 1))], 1)
    true = (rays * depth[[200, 380], [250, 480]][:, None]) @ T[:3, :3].T + T[:3, 3]
    true_mm = float(np.linalg.norm(true[0] - true[1]))
    assert abs(distance["mm"] - true_mm) < 4 * distance["sigma_mm"]
    assert 0 < distance["sigma_mm"] < 0.1 * true_mm


def test_the_wall_is_one_plane_facing_the_home_camera(wall):
    pytest.importorskip("open3d")
    root, truth, cal = wall
    run = measure_dataset(load_dataset(root), load_calibration(cal), scene=SceneOptions())
    (sp,) = run.scenes
    assert sp.shape is not None and sp.shape.planes
    plane = sp.shape.planes[0]
    assert plane.inliers > 0.8 * len(sp.xyz_mm)
    # The true wall's normal, in the base frame: the surface's u x v.
    (surface,) = truth["scene"]["surfaces"]
    normal = np.cross(surface["u_axis"], surface["v_axis"])
    assert abs(float(plane.normal @ normal)) > np.cos(np.radians(3.0))
    assert sp.shape.normals.shape == sp.xyz_mm.shape
