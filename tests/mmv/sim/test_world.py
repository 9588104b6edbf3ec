import json
from pathlib import Path

import numpy as np
import pytest

from mmv.calibration.camera import project, undistort_exact
from mmv.calibration.geometry import T_base_end_from_angles
from mmv.errors import InputError
from mmv.formats.dataset import load_dataset
from mmv.sim.synthetic import synthesize
from mmv.sim.world import Scene, SimConfig, paper_hand_eye
from mmv.sim.writer import simulate_session

from ..json_close import assert_json_close


def test_same_seed_same_bytes(tmp_path):
    cfg = SimConfig(groups=1, measure_triples=1, seed=3)
    simulate_session(cfg, tmp_path / "a")
    simulate_session(cfg, tmp_path / "b")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*")
                   if p.is_file())
    assert len(files) == 2 + 6
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    simulate_session(SimConfig(groups=1, measure_triples=1, seed=4), tmp_path / "c")
    assert (tmp_path / "a/dataset.json").read_bytes() != (tmp_path / "c/dataset.json").read_bytes()


def test_protocol_and_encoders(tmp_path):
    cfg = SimConfig(groups=4, poses_only=True, motion_error_deg=0.02, seed=1)
    truth = simulate_session(cfg, tmp_path)
    ds = load_dataset(tmp_path)
    d = cfg.encoder_resolution_deg
    assert len(ds.groups) == 4 and len(ds.measure) == 1
    raw = json.loads((tmp_path / "dataset.json").read_text())
    for g, rg, tg in zip(ds.groups, raw["groups"], truth["groups"]):
        c0, c1, c2 = ([s["commanded_pitch_deg"], s["commanded_yaw_deg"]] for s in rg["stations"])
        # s1: pitch moved by alpha, s2: then yaw by beta (commanded, in whole counts).
        assert c1[0] - c0[0] == pytest.approx(cfg.alpha_deg, abs=d) and c1[1] == c0[1]
        assert c2[1] - c1[1] == pytest.approx(cfg.beta_deg, abs=d) and c2[0] == c1[0]
        for st, t in zip(g, tg):
            # Encoders quantise the true angles to their resolution.
            assert abs(st.pitch_deg - t["true_pitch_deg"]) <= d / 2 + 1e-12
            assert abs(st.yaw_deg - t["true_yaw_deg"]) <= d / 2 + 1e-12
            assert round(st.pitch_deg / d) * d == pytest.approx(st.pitch_deg)
    np.testing.assert_allclose(np.array(truth["hand_eye"]["R"]), paper_hand_eye()[:3, :3])


def test_rendered_rays_agree_with_the_projection_model():
    scene = Scene(SimConfig())
    pu, pv = np.meshgrid(np.arange(100, 110), np.arange(50, 55))
    rays = scene.rays.sample_rays(pu.ravel(), pv.ravel())  # (N, S, S, 2), rows first
    offsets = scene.rays.offsets_px
    u = np.broadcast_to(pu.ravel()[:, None, None] + offsets[None, None, :], rays.shape[:3])
    v = np.broadcast_to(pv.ravel()[:, None, None] + offsets[None, :, None], rays.shape[:3])
    q = project(np.concatenate([rays.reshape(-1, 2), np.ones((rays.size // 2, 1))], 1),
                scene.camera)
    np.testing.assert_allclose(q, np.stack([u.ravel(), v.ravel()], 1), atol=1e-3)
    exact = undistort_exact(np.array([[0.0, 0.0], [719.0, 575.0]]), scene.camera)
    back = project(np.c_[exact, np.ones(2)], scene.camera)
    np.testing.assert_allclose(back, [[0.0, 0.0], [719.0, 575.0]], atol=1e-9)


def test_board_faces_the_camera_at_home():
    scene = Scene(SimConfig(distance_mm=700.0))
    T = scene.T_cam_board(T_base_end_from_angles(0.0, 0.0))
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    centre = T[:3, :3] @ [75.0, 75.0, 0.0] + T[:3, 3]
    np.testing.assert_allclose(centre, [0, 0, 700.0], atol=1e-9)


@pytest.mark.parametrize("field,value,match", [
    ("distance_mm", 0, "distance_mm must be > 0"),
    ("intrinsics_images", 2, "intrinsics_images must be 0 or at least 3"),
    ("write_camera", False, "needs intrinsics_images"),
])
def test_bad_config(field, value, match):
    with pytest.raises(InputError, match=match):
        SimConfig(**{field: value})


def test_motions_too_large_for_the_view(tmp_path):
    with pytest.raises(InputError, match="does not fit in|does not stay in view"):
        simulate_session(SimConfig(alpha_deg=60.0, poses_only=True), tmp_path)


# ChArUco boards, occluders and rolled boards. Small images keep the renders fast.
SMALL = dict(image_size=(480, 384), K=((380.0, 0.0, 239.5), (0.0, 380.0, 191.5), (0.0, 0.0, 1.0)),
             distance_mm=400.0)
# cornerSubPix on a clean render (no sensor noise, 0.7 px blur) of a tilted, distorted view:
# its own bias, a few hundredths of a pixel (the render is exact, see the next test).
CLEAN_MEDIAN_PX = 0.1
CLEAN_WORST_PX = 0.3


def _detect_charuco(scene, image):
    import cv2

    from mmv.calibration.boards import opencv_charuco_board

    detector = cv2.aruco.CharucoDetector(opencv_charuco_board(scene.board))
    corners, ids, _, _ = detector.detectBoard(image)
    if ids is None:
        return np.zeros(0, int), np.zeros((0, 2))
    return ids.ravel(), corners.reshape(-1, 2)


def _arm_views(cfg, n, seed):
    from mmv.sim.arm_protocol import ArmProtocol

    scene = Scene(cfg)
    protocol = ArmProtocol(cfg, scene, np.random.default_rng(seed))
    return scene, [protocol.station() for _ in range(n)]


def test_charuco_detections_match_the_truth():
    cfg = SimConfig(board_type="charuco", arm=True, image_noise=0.0, **SMALL)
    scene, stations = _arm_views(cfg, 4, seed=5)
    errors = []
    for k, st in enumerate(stations):
        ids, q = _detect_charuco(scene, scene.render_pose(st.T_cam_board,
                                                          np.random.default_rng(k)))
        assert len(ids) == scene.board.n_corners, (k, st.roll_deg, st.tilt_deg)
        truth = project(scene.corners_board[ids] @ st.T_cam_board[:3, :3].T +
                        st.T_cam_board[:3, 3], scene.camera)
        errors.append(np.linalg.norm(q - truth, axis=1))
    errors = np.concatenate(errors)
    assert np.median(errors) < CLEAN_MEDIAN_PX and errors.max() < CLEAN_WORST_PX


def test_charuco_squares_render_exactly_as_the_chessboard():
    # Nearest-texel sampling puts the texture's square edges exactly where the analytic
    # chessboard has them: around every corner the two renders are the same pixels.
    from mmv.calibration.geometry import homogeneous

    cfg = SimConfig(board_type="charuco", squares=(5, 4), image_noise=0.0, blur_px=0.0,
                    board_roll_deg=20.0, **SMALL)
    scene = Scene(cfg)
    chess = Scene(SimConfig(inner_corners=(4, 3), image_noise=0.0, blur_px=0.0, **SMALL))
    T = scene.T_cam_board(T_base_end_from_angles(np.radians(4.0), np.radians(-3.0)))
    a = scene.render_pose(T, np.random.default_rng(0))
    s = cfg.square_mm
    b = chess.render_pose(T @ homogeneous(np.eye(3), [s, s, 0.0]), np.random.default_rng(0))
    q = np.round(project(scene.corners_board @ T[:3, :3].T + T[:3, 3], scene.camera))
    for u, v in q.astype(int):
        np.testing.assert_array_equal(a[v - 1:v + 2, u - 1:u + 2], b[v - 1:v + 2, u - 1:u + 2])
    assert np.count_nonzero(a != b) > 100  # the markers


def test_occluded_charuco_views_are_partial(tmp_path):
    import cv2

    cfg = SimConfig(board_type="charuco", arm=True, groups=1, measure_triples=0,
                    occlusion=1.0, occluders=1, image_noise=1.0, seed=8, **SMALL)
    truth = simulate_session(cfg, tmp_path)
    scene = Scene(cfg)
    from mmv.sim.render import Occluder

    for st, rec in zip(truth["groups"][0], json.loads(
            (tmp_path / "dataset.json").read_text())["groups"][0]["stations"]):
        occluders = tuple(Occluder(tuple(o["centre_mm"]), tuple(o["size_mm"]), o["angle_deg"],
                                   o["grey"]) for o in st["occluders"])
        assert len(occluders) == 1 and st["hidden_ids"]
        assert list(scene.hidden_ids(occluders)) == st["hidden_ids"]
        ids, q = _detect_charuco(scene, cv2.imread(str(tmp_path / rec["image"]),
                                                   cv2.IMREAD_GRAYSCALE))
        x, y = scene.corners_board[ids, 0], scene.corners_board[ids, 1]
        assert not occluders[0].covers(x, y).any()  # nothing found under the occluder
        clear = ~np.isin(ids, st["hidden_ids"])
        assert clear.sum() >= 0.5 * (scene.board.n_corners - len(st["hidden_ids"]))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = st["T_cam_board"]["R"], st["T_cam_board"]["t_mm"]
        truth_q = project(scene.corners_board[ids] @ T[:3, :3].T + T[:3, 3], scene.camera)
        assert np.linalg.norm(q - truth_q, axis=1)[clear].max() < CLEAN_WORST_PX


def test_occluders_leave_a_part_of_the_board():
    scene = Scene(SimConfig(board_type="charuco", occlusion=1.0, occluders=2))
    rng = np.random.default_rng(1)
    for _ in range(20):
        hidden = scene.hidden_ids(scene.draw_occluders(rng))
        assert 1 <= len(hidden) <= 0.7 * scene.board.n_corners


def test_the_board_mounted_rolled():
    home = T_base_end_from_angles(0.0, 0.0)
    for roll in (45.0, 90.0, 180.0, -135.0):
        scene = Scene(SimConfig(board_roll_deg=roll, distance_mm=700.0))
        T = scene.T_cam_board(home)
        centre = T[:3, :3] @ [75.0, 75.0, 0.0] + T[:3, 3]
        np.testing.assert_allclose(centre, [0, 0, 700.0], atol=1e-9)
        # The first row of corners runs at the roll angle in the image (v points down).
        angle = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
        assert (angle - roll + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)


# Regenerated files against stored ones, which another numpy, OpenCV and BLAS kernel wrote.
# The JSON: every station's pose comes from a few dozen float operations on the seeded draws,
# so it agrees to 1e-12 relative (the last bits moved at 4e-16); 1e-9 mm or deg absolute for
# the values near zero. The images: a grey is a float rounded to 0..255, and a pose that moved
# in its last bit can carry a pixel across a rounding boundary: at most 1 grey, in at most
# 0.1% of the pixels.
STORED_RTOL, STORED_ATOL = 1e-12, 1e-9
STORED_PIXEL_SHARE = 1e-3


@pytest.mark.parametrize("name", ["regression", "regression_arm", "regression_charuco"])
def test_the_stored_sessions_come_out_again(tmp_path, name):
    # data/regression was made before boards, occlusion and arms, and all three before the
    # fast renderer: their JSON must come out as the same values, their images the same
    # pictures.
    import cv2

    data = Path(__file__).resolve().parents[3] / "data" / name
    config = SimConfig(**{k: tuple(tuple(r) if isinstance(r, list) else r for r in v)
                          if isinstance(v, list) else v
                          for k, v in json.loads((data / "truth.json").read_text())["config"]
                          .items() if k != "hand_eye"})
    simulate_session(config, tmp_path)
    for file in ("dataset.json", "truth.json"):
        assert_json_close(json.loads((tmp_path / file).read_text()),
                          json.loads((data / file).read_text()),
                          rtol=STORED_RTOL, atol=STORED_ATOL, where=file)
    stored = sorted((data / "images").glob("*.png"))
    assert len(stored) == 15
    for path in stored:
        got = cv2.imread(str(tmp_path / "images" / path.name), cv2.IMREAD_GRAYSCALE)
        want = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        assert got.shape == want.shape, path.name
        diff = np.abs(got.astype(int) - want.astype(int))
        assert diff.max() <= 1, path.name
        assert np.count_nonzero(diff) <= STORED_PIXEL_SHARE * diff.size, path.name


@pytest.mark.parametrize("changes,match", [
    (dict(squares=(5, 7)), "are for ChArUco boards"),
    (dict(board_type="aruco"), "board_type must be chessboard or charuco"),
    (dict(board_type="charuco", squares=(12, 20)), "more than DICT_5X5_100 holds"),
    (dict(board_type="charuco", marker_mm=40.0), "marker_mm: must be positive and smaller"),
    (dict(occlusion=1.5), "occlusion must be a fraction"),
    (dict(occlusion=0.5, poses_only=True), "occlusion hides parts of rendered images"),
    (dict(arm=True, board_roll_deg=10.0), "board_roll_deg is for pan/tilt sessions"),
    (dict(arm_tilt_deg=80.0), "arm_tilt_deg must be in 0..75"),
    (dict(arm_roll_range_deg=0.0), r"arm_roll_range_deg must be in \(0, 360\]"),
])
def test_bad_board_and_arm_config(changes, match):
    with pytest.raises(InputError, match=match):
        SimConfig(**changes)


def test_an_imperfect_head_moves_the_camera_along_its_true_axes():
    config = SimConfig(groups=2, measure_triples=0, poses_only=True, seed=4,
                       axis_offset_mm=2.0, axis_skew_deg=0.3, encoder_scale_ppm=500.0,
                       backlash_deg=0.1, motion_error_deg=0.0, encoder_resolution_deg=0.0)
    session = synthesize(config)
    truth, dataset = session.truth_json, session.dataset_json
    yaw, pitch = truth["kinematics"]["joints"]
    assert (yaw["name"], pitch["name"]) == ("yaw", "pitch")
    assert pitch["point_mm"] == [0.0, 0.0, 2.0] and pitch["scale"] == pytest.approx(1.0005)
    assert np.degrees(np.arccos(np.dot(yaw["axis"], pitch["axis"]))) == pytest.approx(89.7)
    stations = [s for g in dataset["groups"] for s in g["stations"]]
    truths = [s for g in truth["groups"] for s in g]
    for st, true in zip(stations, truths):
        # Exact encoders: the reading is the motor's angle over the scale; the output lags
        # the motor by half the backlash against the way the joint last moved.
        yaw_sign, pitch_sign = st["approach"]
        assert true["true_pitch_deg"] == pytest.approx(
            1.0005 * st["commanded_pitch_deg"] - pitch_sign * 0.05, abs=1e-9)
        assert st["pitch_deg"] == pytest.approx(st["commanded_pitch_deg"], abs=1e-9)
        assert true["true_yaw_deg"] == pytest.approx(
            1.0005 * st["commanded_yaw_deg"] - yaw_sign * 0.05, abs=1e-9)
    # Within a triple, s1 comes up in pitch and s2 up in yaw.
    assert [s["approach"][1] for s in dataset["groups"][0]["stations"]][1] == 1
    assert [s["approach"][0] for s in dataset["groups"][0]["stations"]][2] == 1


def test_an_ideal_head_writes_no_chain_and_records_the_approach_as_capture_does():
    session = synthesize(SimConfig(groups=1, measure_triples=1, poses_only=True))
    assert "kinematics" not in session.truth_json
    stations = [s for part in ("groups", "measure") for g in session.dataset_json[part]
                for s in g["stations"]]
    assert all(s["approach"] in ([1, 1], [1, -1], [-1, 1], [-1, -1]) for s in stations)


@pytest.mark.parametrize("changes,match", [
    (dict(arm=True, axis_offset_mm=1.0), "are for pan/tilt heads"),
    (dict(axis_skew_deg=30.0), "axis_skew_deg must be within"),
    (dict(backlash_deg=-0.1), "backlash_deg must be in"),
])
def test_imperfect_heads_are_checked(changes, match):
    with pytest.raises(InputError, match=match):
        SimConfig(**changes)
