"""The synthetic-session generator: exact on noise-free data, the simulator's files, in memory."""

import json

import numpy as np
import pytest

from mmv.errors import InputError
from mmv.formats.dataset import load_dataset
from mmv.session import Session
from mmv.sim.synthetic import Outliers, synthesize
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session, write_session

# Noise-free sessions: X comes out at 1e-12 (refine) to 1e-10 (PnP-based methods), in mm and
# rotation-matrix entries; this is the bound the issue asks for.
EXACT = 1e-6
# Encoders this fine quantise the angles by about 1e-11 rad, and keep the refinement's
# joint-angle prior positive (a dataset's resolution must be).
EXACT_ENCODER_DEG = 1e-9
NOISE_FREE = dict(corner_noise_px=0.0, motion_error_deg=0.0,
                  encoder_resolution_deg=EXACT_ENCODER_DEG, measure_triples=0)


@pytest.mark.parametrize("method", ["refine", "bm", "park"])
def test_a_noise_free_corner_session_solves_to_the_true_x(method):
    synthetic = synthesize(SimConfig(groups=5, seed=3, **NOISE_FREE), corners=True)
    result = synthetic.session().solve(method)
    assert len(result.used_groups) == 5
    assert np.abs(result.X - synthetic.scene.X).max() < EXACT


@pytest.mark.parametrize("arm", [False, True])
def test_a_noise_free_pose_session_solves_to_the_true_x(arm):
    extra = dict(arm_translation_noise_mm=0.0, arm_rotation_noise_deg=0.0) if arm else {}
    synthetic = synthesize(SimConfig(groups=4, poses_only=True, arm=arm, seed=5,
                                     **NOISE_FREE, **extra))
    assert not synthetic.images
    result = synthetic.session().solve("park")
    assert np.abs(result.X - synthetic.scene.X).max() < EXACT


def test_the_simulator_writes_the_generated_session(tmp_path):
    config = SimConfig(groups=2, measure_triples=1, intrinsics_images=3, seed=11)
    synthetic = synthesize(config)
    truth = simulate_session(config, tmp_path / "a")
    assert truth == synthetic.truth_json
    assert json.loads((tmp_path / "a/dataset.json").read_text()) == synthetic.dataset_json
    assert sorted(synthetic.images) == sorted(
        str(p.relative_to(tmp_path / "a")) for p in (tmp_path / "a").rglob("*.png"))
    write_session(synthetic, tmp_path / "b")
    for path in (tmp_path / "a").rglob("*"):
        if path.is_file():
            other = tmp_path / "b" / path.relative_to(tmp_path / "a")
            assert path.read_bytes() == other.read_bytes(), path.name


def test_the_session_in_memory_is_the_written_folders(tmp_path):
    config = SimConfig(groups=1, measure_triples=0, seed=7)
    synthetic = synthesize(config)
    write_session(synthetic, tmp_path)
    in_memory, on_disk = synthetic.session(workers=1), Session.open(tmp_path, workers=1)
    read = load_dataset(tmp_path)
    assert synthetic.dataset.board == read.board and synthetic.dataset.setup == read.setup
    assert synthetic.dataset.encoder_resolution_deg == read.encoder_resolution_deg
    for mem, disk in zip(in_memory.observations[0], on_disk.observations[0]):
        assert mem.station.where == disk.station.where
        assert mem.station.image.name == disk.station.image.name
        np.testing.assert_array_equal(mem.T_base_end, disk.T_base_end)
        np.testing.assert_array_equal(mem.q_px, disk.q_px)
        np.testing.assert_array_equal(mem.T_cam_board, disk.T_cam_board)


def test_a_corner_session_written_is_its_board_pose_dataset(tmp_path):
    synthetic = synthesize(SimConfig(groups=2, measure_triples=0, seed=2), corners=True)
    write_session(synthetic, tmp_path)
    read = load_dataset(tmp_path)
    session = synthetic.session()
    for obs, station in zip(session.observations[0], read.groups[0]):
        np.testing.assert_array_equal(obs.T_cam_board, station.board_pose)
        assert obs.q_px.shape == (36, 2) and station.image is None
    assert not (tmp_path / "images").exists()


def test_the_same_generator_gives_the_same_corners():
    config = SimConfig(groups=3, measure_triples=1, seed=1)
    a = synthesize(config, corners=True, rng=np.random.default_rng(9))
    b = synthesize(config, corners=True, rng=np.random.default_rng(9))
    c = synthesize(config, corners=True)
    assert a.dataset_json == b.dataset_json and a.dataset_json != c.dataset_json
    assert len(a.measure) == 1 and a.measure[0][0].where == "measure[0].stations[0]"
    for va, vb in zip(a.groups[2], b.groups[2]):
        np.testing.assert_array_equal(va.q_px, vb.q_px)


def test_outliers_are_where_the_truth_says():
    config = SimConfig(groups=10, measure_triples=0, corner_noise_px=0.0, seed=4)
    synthetic = synthesize(config, corners=True, rng=np.random.default_rng(4),
                           outliers=Outliers(slip=True, hidden=3, blurred=2))
    views = [v for g in synthetic.groups for v in g]
    kinds = [k for v in views for k in v.outliers]
    assert kinds.count("hidden") == 3 and kinds.count("blurred") == 2
    assert "slip" in kinds
    records = [r for g in synthetic.truth_json["groups"] for r in g]
    assert [tuple(r["outliers"]) for r in records] == [v.outliers for v in views]
    for view, record in zip(views, records):
        n = len(view.ids)
        assert (0.4 * 36 <= n <= 0.6 * 36) if "hidden" in view.outliers else n == 36
        true_q = synthetic.scene.corners_px(view.T_view_true)[view.ids]
        error_px = np.abs(view.q_px - true_q).max()
        if "slip" in view.outliers or "blurred" in view.outliers:
            assert error_px > 0.1
        else:
            assert error_px < 1e-9
        if "slip" in view.outliers:
            assert 0.2 <= abs(record["slip_pitch_deg"]) <= 0.5


@pytest.mark.parametrize("kwargs,config,match", [
    (dict(outliers=Outliers(hidden=1)), {}, "outliers are injected into corner sessions"),
    (dict(corners=True), dict(occlusion=0.3), "a corner session renders no image"),
    (dict(corners=True, outliers=Outliers(slip=True)), dict(arm=True),
     "a slip is of a pan/tilt unit's pitch encoder"),
])
def test_impossible_sessions_are_refused(kwargs, config, match):
    with pytest.raises(InputError, match=match):
        synthesize(SimConfig(groups=1, **config), **kwargs)


def test_a_session_without_intrinsics_calibrates_them_from_its_images_in_memory():
    synthetic = synthesize(SimConfig(groups=1, measure_triples=0, intrinsics_images=5,
                                     write_camera=False, seed=12))
    assert synthetic.dataset.camera is None and len(synthetic.dataset.intrinsics_images) == 5
    session = synthetic.session(workers=1)
    assert session.intrinsics is not None
    # Five views of a 6x6 board: the focal length within half a percent (it comes out at
    # 0.1 %; 570 px).
    assert session.camera.K[0, 0] == pytest.approx(570.0, rel=0.005)
    # Every view is observed, or refused with its reason: intrinsics from five views are
    # good to a few tenths of a percent, and a station near the edge of the view can then
    # miss the symmetric board's order check by a little.
    views = session.observations[0]
    assert sum(o.T_cam_board is not None for o in views) >= 2
    assert all(o.T_cam_board is not None or o.failure for o in views)
