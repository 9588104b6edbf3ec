"""Eye-to-hand (docs/formats.md, "Setups"): the camera fixed in base, the board on the end."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mmv.calibration.geometry import invert, rotation_error_rad
from mmv.calibration.refine import refine_hand_eye
from mmv.calibration.stations import JointPrior
from mmv.cli import main
from mmv.errors import InputError
from mmv.formats.dataset import load_dataset
from mmv.formats.records import pose_from_json
from mmv.pipeline import Timings, corner_stations, observe
from mmv.session import calibrate_dataset
from mmv.sim.world import SimConfig
from mmv.sim.writer import simulate_session

EXACT = dict(arm=True, eye_to_hand=True, groups=4, measure_triples=1, inner_corners=(9, 6),
             arm_translation_noise_mm=0.0, arm_rotation_noise_deg=0.0, seed=5)


def _error(X, X_true):
    return (float(np.degrees(rotation_error_rad(X[:3, :3], X_true[:3, :3]))),
            float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])))


@pytest.fixture(scope="module")
def exact_poses(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("e2h") / "poses"
    simulate_session(SimConfig(poses_only=True, corner_noise_px=0.0, **EXACT), out)
    return out


def test_the_simulator_puts_the_board_on_the_flange(exact_poses):
    truth = json.loads((exact_poses / "truth.json").read_text())
    assert truth["setup"] == "eye_to_hand"
    X = pose_from_json(truth["hand_eye"])  # T_base_cam
    ds = load_dataset(exact_poses)
    assert ds.setup == "eye_to_hand" and ds.hand_eye_frames == ("base", "camera")
    # T_end_board = inv(T_base_end) @ T_base_cam @ T_cam_board is the same at every station.
    boards = [invert(s.T_base_end) @ X @ s.board_pose for g in ds.groups for s in g]
    assert all(np.allclose(B, boards[0], atol=1e-9) for B in boards)


@pytest.mark.parametrize("method", ["park", "tsai", "lm", "shah", "li"])
def test_noise_free_eye_to_hand_poses_give_X_exactly(exact_poses, method):
    run = calibrate_dataset(load_dataset(exact_poses), method)
    X_true = pose_from_json(json.loads((exact_poses / "truth.json").read_text())["hand_eye"])
    rot, trans = _error(run.result.X, X_true)
    assert rot < 1e-9 and trans < 1e-9


def test_refine_on_exact_eye_to_hand_corners_gives_X_exactly(exact_poses):
    """The refinement on exact corners (projected from the truth) of inverted readings."""
    from dataclasses import replace

    from mmv.calibration.camera import project_from

    ds = load_dataset(exact_poses)
    obs = observe(ds.groups, ds, ds.camera, Timings())
    p = ds.board.corners_mm()
    obs = tuple(tuple(replace(o, q_px=project_from(o.T_cam_board, p, ds.camera),
                              ids=np.arange(len(p)), p_board_mm=p) for o in g) for g in obs)
    stations = corner_stations(obs, ds.setup)
    assert all(s.inverted_reading for s in stations)
    prior = JointPrior.from_platform(None, rotation_precision_deg=0.01,
                                     translation_precision_mm=0.05)
    res = refine_hand_eye(stations, ds.camera, prior)
    X_true = pose_from_json(json.loads((exact_poses / "truth.json").read_text())["hand_eye"])
    rot, trans = _error(res.X, X_true)
    assert rot < 1e-9 and trans < 1e-7


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("e2h") / "rendered"
    simulate_session(SimConfig(**(EXACT | {"arm_translation_noise_mm": 0.1,
                                           "arm_rotation_noise_deg": 0.02})), out)
    return out


def test_calibrate_and_measure_name_their_frames(rendered, tmp_path):
    cal = tmp_path / "cal.json"
    result = CliRunner().invoke(main, ["calibrate", str(rendered), "-o", str(cal)])
    assert result.exit_code == 0, result.output
    assert "Hand-eye X = T_base_cam by refine" in result.output
    got = json.loads(cal.read_text())
    assert got["setup"] == "eye_to_hand"
    assert (got["hand_eye"]["parent"], got["hand_eye"]["child"]) == ("base", "camera")
    truth = json.loads((rendered / "truth.json").read_text())
    rot, trans = _error(pose_from_json(got["hand_eye"]), pose_from_json(truth["hand_eye"]))
    assert rot < 0.1 and trans < 1.5
    out = tmp_path / "m.json"
    result = CliRunner().invoke(main, ["measure", str(rendered), "--calibration", str(cal),
                                       "-o", str(out)])
    assert result.exit_code == 0, result.output
    m = json.loads(out.read_text())
    assert m["frame"] == "end"
    # The points ride on the end: against the true corners in the end frame.
    p = np.array(m["triples"][0]["points_mm"])
    assert np.linalg.norm(p - np.array(truth["corners_base_mm"]), axis=1).max() < 2.0


def test_a_calibration_of_the_other_setup_is_refused(rendered, tmp_path):
    from mmv.formats.calibration_file import load_calibration
    from mmv.measure import measure_dataset

    cal = tmp_path / "cal.json"
    CliRunner().invoke(main, ["calibrate", str(rendered), "-o", str(cal), "--method", "park"])
    raw = json.loads(cal.read_text())
    raw["setup"], raw["hand_eye"]["parent"] = "eye_in_hand", "end"
    cal.write_text(json.dumps(raw))
    with pytest.raises(InputError, match="setup: 'eye_in_hand', but"):
        measure_dataset(load_dataset(rendered), load_calibration(cal))


def test_an_unknown_setup_is_refused(exact_poses, tmp_path):
    import shutil

    shutil.copytree(exact_poses, tmp_path / "d")
    manifest = json.loads((tmp_path / "d" / "dataset.json").read_text())
    manifest["setup"] = "eye_on_base"
    (tmp_path / "d" / "dataset.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="setup: 'eye_on_base' is not one of"):
        load_dataset(tmp_path / "d")
