"""6-DOF arm sessions of the simulator (mmv.sim.arm): poses, noise, rolls, views, bytes."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mmv.calibration.camera import project_from
from mmv.calibration.geometry import invert, rotation_error_rad
from mmv.formats.dataset import load_dataset
from mmv.sim.arm import ARM_HAND_EYE_T_MM, PRECISION_PER_NOISE, camera_in_board
from mmv.sim.world import Scene, SimConfig
from mmv.sim.writer import simulate_session

SMALL = dict(image_size=(480, 384), K=((380.0, 0.0, 239.5), (0.0, 380.0, 191.5), (0.0, 0.0, 1.0)),
             distance_mm=400.0)
# With n draws of a Gaussian, the sample std is within this fraction of sigma (about 5 of its
# own standard errors at n = 200).
STD_TOLERANCE = 0.25
# No draw of a Gaussian is further than this many sigma (1 in 1.7 million per draw).
WORST_SIGMA = 5.0


def _pose(obj):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = obj["R"], obj["t_mm"]
    return T


def _stations(truth):
    return [s for g in truth["groups"] + truth["measure"] for s in g]


def test_noise_free_arm_session_is_exact(tmp_path):
    cfg = SimConfig(arm=True, groups=3, measure_triples=1, poses_only=True, corner_noise_px=0.0,
                    arm_translation_noise_mm=0.0, arm_rotation_noise_deg=0.0, seed=2)
    truth = simulate_session(cfg, tmp_path)
    ds = load_dataset(tmp_path)
    assert [len(g) for g in ds.groups] == [3, 3, 3] and [len(t) for t in ds.measure] == [3]
    assert ds.precision_deg > 0
    X, T_base_board = _pose(truth["hand_eye"]), _pose(truth["T_base_board"])
    np.testing.assert_allclose(X[:3, 3], ARM_HAND_EYE_T_MM, atol=1e-12)
    assert truth["setup"] == "eye_in_hand"
    for st, t in zip([s for g in ds.groups + ds.measure for s in g], _stations(truth)):
        np.testing.assert_allclose(st.end_pose, _pose(t["T_base_end"]), atol=1e-12)
        np.testing.assert_allclose(st.board_pose, _pose(t["T_cam_board"]), atol=1e-12)
        # The chain of docs/conventions.md closes on the fixed board.
        np.testing.assert_allclose(st.end_pose @ X @ st.board_pose, T_base_board, atol=1e-9)


def test_park_recovers_the_hand_eye_of_a_noise_free_arm_session(tmp_path):
    # An independent reader of the same files: the pipeline's park solver.
    from mmv.session import calibrate_dataset

    cfg = SimConfig(arm=True, groups=3, measure_triples=0, poses_only=True, corner_noise_px=0.0,
                    arm_translation_noise_mm=0.0, arm_rotation_noise_deg=0.0, seed=6)
    simulate_session(cfg, tmp_path)
    X = calibrate_dataset(load_dataset(tmp_path), "park", None, "sb", 1, None).result.X
    X_true = cfg.true_hand_eye()
    assert rotation_error_rad(X[:3, :3], X_true[:3, :3]) < 1e-9
    np.testing.assert_allclose(X[:3, 3], X_true[:3, 3], atol=1e-9)


def test_reported_end_poses_carry_the_configured_noise(tmp_path):
    cfg = SimConfig(arm=True, groups=67, measure_triples=0, poses_only=True, seed=3,
                    arm_translation_noise_mm=0.2, arm_rotation_noise_deg=0.05)
    truth = simulate_session(cfg, tmp_path)
    ds = load_dataset(tmp_path)
    dt, dw = [], []
    for st, t in zip([s for g in ds.groups for s in g], _stations(truth)):
        T_true = _pose(t["T_base_end"])
        dt.append(st.end_pose[:3, 3] - T_true[:3, 3])
        dw.append(np.degrees(Rotation.from_matrix(T_true[:3, :3].T @ st.end_pose[:3, :3])
                             .as_rotvec()))
    dt, dw = np.array(dt), np.array(dw)  # (201, 3) mm, base; (201, 3) deg, end
    for err, sigma in ((dt, 0.2), (dw, 0.05)):
        assert np.all(np.abs(err.std(axis=0) / sigma - 1) < STD_TOLERANCE)
        assert np.abs(err).max() < WORST_SIGMA * sigma
        assert np.all(np.abs(err.mean(axis=0)) < WORST_SIGMA * sigma / np.sqrt(len(err)))
    assert ds.rotation_precision_deg == pytest.approx(PRECISION_PER_NOISE * 0.05)
    assert ds.raw["platform"]["translation_precision_mm"] == pytest.approx(0.2)


def test_rolls_cover_the_circle_and_tilts_stay_in_the_cone(tmp_path):
    cfg = SimConfig(arm=True, groups=20, measure_triples=0, poses_only=True, seed=4)
    stations = _stations(simulate_session(cfg, tmp_path))
    rolls = np.array([s["roll_deg"] for s in stations])
    tilts = np.array([s["tilt_deg"] for s in stations])
    assert np.all((rolls >= -180) & (rolls < 180))
    assert np.all(np.histogram(rolls, bins=8, range=(-180, 180))[0] >= 2)  # every 45 deg
    steps = np.abs((np.diff(rolls.reshape(-1, 3), axis=1) + 180) % 360 - 180)
    assert np.mean(steps > 90) > 0.3  # consecutive views often roll by more than 90 deg
    assert tilts.max() <= cfg.arm_tilt_deg and tilts.max() > 0.8 * cfg.arm_tilt_deg
    for s in stations:
        # The recorded roll is the pose's: the board's x axis appears turned by -roll.
        R = _pose(s["T_cam_board"])[:3, :3]
        got = -np.degrees(np.arctan2(R[1, 0], R[0, 0]))
        assert (got - s["roll_deg"] + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-9)
        # And the tilt is the angle between the optical axis and the board's normal.
        assert np.degrees(np.arccos(R[2, 2])) == pytest.approx(s["tilt_deg"], abs=1e-9)


def test_a_restricted_roll_range():
    from mmv.sim.arm_protocol import ArmProtocol

    cfg = SimConfig(arm=True, arm_roll_range_deg=40.0)
    protocol = ArmProtocol(cfg, Scene(cfg), np.random.default_rng(0))
    assert all(abs(protocol.station().roll_deg) <= 20.0 for _ in range(30))


def test_every_board_is_in_view(tmp_path):
    cfg = SimConfig(arm=True, groups=10, measure_triples=1, poses_only=True,
                    inner_corners=(9, 6), square_mm=26.2, seed=5)
    truth = simulate_session(cfg, tmp_path)
    scene = Scene(cfg)
    w, h = cfg.image_size
    x0, x1, y0, y1 = scene.plate_mm
    plate = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    for s in _stations(truth):
        T = _pose(s["T_cam_board"])
        q = project_from(T, np.r_[plate, scene.corners_board], scene.camera)
        assert np.all((q >= 0) & (q <= [w - 1, h - 1]))
        # The camera looks at the board's printed face from distance_mm.
        p_cam = plate @ T[:3, :3].T + T[:3, 3]
        assert np.all(p_cam[:, 2] > 0.5 * cfg.distance_mm)


def test_camera_in_board_at_tilt_and_roll_zero_is_the_home_view():
    T = camera_in_board(0.0, 1.0, 0.0, np.array([10.0, 20.0, 0.0]), 500.0)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(invert(T)[:3, 3], [-10.0, -20.0, 500.0], atol=1e-12)


def test_arm_same_seed_same_bytes(tmp_path):
    cfg = SimConfig(arm=True, board_type="charuco", groups=1, measure_triples=0, occlusion=0.5,
                    seed=9, **SMALL)
    simulate_session(cfg, tmp_path / "a")
    simulate_session(cfg, tmp_path / "b")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*")
                   if p.is_file())
    assert len(files) == 2 + 3
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    raw = json.loads((tmp_path / "a/dataset.json").read_text())
    assert raw["board"]["type"] == "charuco" and "end_pose" in raw["groups"][0]["stations"][0]
    simulate_session(dataclasses.replace(cfg, seed=10), tmp_path / "c")
    assert (tmp_path / "a/dataset.json").read_bytes() != (tmp_path / "c/dataset.json").read_bytes()


def test_arm_noise_does_not_move_the_views(tmp_path):
    # Noise-free and noisy sessions of one seed are the same views, reported differently.
    a = simulate_session(SimConfig(arm=True, groups=2, poses_only=True, seed=1,
                                   arm_translation_noise_mm=0.0, arm_rotation_noise_deg=0.0),
                         tmp_path / "a")
    b = simulate_session(SimConfig(arm=True, groups=2, poses_only=True, seed=1), tmp_path / "b")
    assert [s["T_base_end"] for s in _stations(a)] == [s["T_base_end"] for s in _stations(b)]


def test_the_board_too_large_for_any_view(tmp_path):
    from mmv.errors import InputError

    with pytest.raises(InputError, match="does not fit in the image"):
        simulate_session(SimConfig(arm=True, poses_only=True, distance_mm=150.0), tmp_path)


def _errors(ds, truth):
    """(n, 3) flange positions, (n, 3) translation errors mm, (n, 3) rotation errors rad."""
    t, dt, dw = [], [], []
    for st, rec in zip([s for g in ds.groups for s in g], _stations(truth)):
        T_true = _pose(rec["T_base_end"])
        t.append(T_true[:3, 3])
        dt.append(st.end_pose[:3, 3] - T_true[:3, 3])
        dw.append(Rotation.from_matrix(T_true[:3, :3].T @ st.end_pose[:3, :3]).as_rotvec())
    return np.array(t), np.array(dt), np.array(dw)


def test_wholly_pose_correlated_noise_is_a_linear_function_of_the_flange_position(tmp_path):
    cfg = SimConfig(arm=True, groups=20, measure_triples=0, poses_only=True, seed=4,
                    arm_translation_noise_mm=0.3, arm_rotation_noise_deg=0.03,
                    arm_correlated_noise=1.0)
    truth = simulate_session(cfg, tmp_path)
    t, dt, dw = _errors(load_dataset(tmp_path), truth)
    design = np.column_stack([t, np.ones(len(t))])
    for err, sigma in ((dt, 0.3), (np.degrees(dw), 0.03)):
        fit, *_ = np.linalg.lstsq(design, err, rcond=None)
        # Linear to first order (the rotation's composition): nothing of it is random.
        assert np.abs(design @ fit - err).max() < 1e-3 * sigma
        assert 0.1 * sigma < err.std() < 2 * sigma


def test_half_correlated_noise_keeps_the_views_and_a_random_part(tmp_path):
    base = dict(arm=True, groups=20, measure_triples=0, poses_only=True, seed=4,
                arm_translation_noise_mm=0.3, arm_rotation_noise_deg=0.03)
    a = simulate_session(SimConfig(**base), tmp_path / "a")
    b = simulate_session(SimConfig(**base, arm_correlated_noise=0.5), tmp_path / "b")
    assert [s["T_base_end"] for s in _stations(a)] == [s["T_base_end"] for s in _stations(b)]
    t, dt, _ = _errors(load_dataset(tmp_path / "b"), b)
    design = np.column_stack([t, np.ones(len(t))])
    fit, *_ = np.linalg.lstsq(design, dt, rcond=None)
    random_part = (design @ fit - dt).std(axis=0)
    assert np.all(np.abs(random_part / (0.3 * np.sqrt(0.5)) - 1) < STD_TOLERANCE)


def test_correlated_noise_is_a_share():
    from mmv.errors import InputError

    with pytest.raises(InputError, match="arm_correlated_noise must be a share"):
        SimConfig(arm=True, arm_correlated_noise=1.5)
