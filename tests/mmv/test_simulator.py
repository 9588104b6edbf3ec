import json

import numpy as np
import pytest

from mmv.calibration.camera import project, undistort_exact
from mmv.calibration.geometry import t_base_end
from mmv.dataset import load_dataset
from mmv.errors import InputError
from mmv.simulator import Scene, SimConfig, paper_hand_eye, simulate_session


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
    rays = scene._subpixel_rays(100, 110, 50, 55)
    S = 4
    offsets = (np.arange(S) + 0.5) / S - 0.5
    u = (np.arange(100, 110)[:, None] + offsets).ravel()
    v = (np.arange(50, 55)[:, None] + offsets).ravel()
    uu, vv = np.meshgrid(u, v)
    q = project(np.concatenate([rays.reshape(-1, 2), np.ones((rays.size // 2, 1))], 1),
                scene.camera)
    np.testing.assert_allclose(q, np.stack([uu.ravel(), vv.ravel()], 1), atol=1e-3)
    exact = undistort_exact(np.array([[0.0, 0.0], [719.0, 575.0]]), scene.camera)
    back = project(np.c_[exact, np.ones(2)], scene.camera)
    np.testing.assert_allclose(back, [[0.0, 0.0], [719.0, 575.0]], atol=1e-9)


def test_board_faces_the_camera_at_home():
    scene = Scene(SimConfig(distance_mm=700.0))
    T = scene.T_cam_board(t_base_end(0.0, 0.0))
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
    with pytest.raises(InputError, match="does not stay in view"):
        simulate_session(SimConfig(alpha_deg=60.0, poses_only=True), tmp_path)
